#!/usr/bin/env bash
# Creates the Python reference environment for benches/compare (LeRobot 0.6.1 + ONNX Runtime),
# OUTSIDE the repository. Takes several minutes (torch from the Python package index is the ~5 GB CUDA build; it is
# only ever run on the CPU).
#
#   benches/compare/setup.sh                 # venv in $HOME/.cache/wrist-compare/venv
#   WRIST_COMPARE_VENV=/some/dir benches/compare/setup.sh
#
# Needs Python 3.12 (lerobot 0.6.1 requires it). With pyenv the default is PYENV_VERSION=3.12.1;
# set PYTHON=/path/to/python3.12 to use another interpreter.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
venv="${WRIST_COMPARE_VENV:-$HOME/.cache/wrist-compare/venv}"
case "$venv" in
  "$(cd "$here/../.." && pwd)"/*) echo "refusing to create the venv inside the repository: $venv" >&2; exit 2 ;;
esac
if [ -n "${PYTHON:-}" ]; then
  py=("$PYTHON")
elif command -v pyenv >/dev/null 2>&1; then
  py=(env "PYENV_VERSION=${PYENV_VERSION:-3.12.1}" python)
else
  py=(python3.12)
fi
ver="$("${py[@]}" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
if [ "$ver" != "3.12" ]; then
  echo "need Python 3.12 for lerobot 0.6.1, got $ver (set PYTHON=...)" >&2; exit 2
fi
if [ ! -x "$venv/bin/python" ]; then
  mkdir -p "$(dirname "$venv")"
  "${py[@]}" -m venv "$venv"
fi
"$venv/bin/python" -m pip install --upgrade pip
"$venv/bin/python" -m pip install -r "$here/requirements.txt"
"$venv/bin/python" - <<'PY'
import importlib.metadata as m
for p in ["lerobot", "torch", "diffusers", "onnx", "onnxscript", "onnxruntime", "numpy"]:
    print(f"{p}=={m.version(p)}")
PY
echo "venv ready: $venv"
