#!/usr/bin/env bash
# wrist / ONNX Runtime / PyTorch side by side, one run on one machine (see README.md here).
#
#   benches/compare/setup.sh        # once: the Python reference venv, outside the repo
#   benches/compare/run.sh          # small + pusht, f32/f16/i8 blobs
#   CONFIGS=small RUNS=30 benches/compare/run.sh
#
# Environment: WRIST_COMPARE_VENV (default $HOME/.cache/wrist-compare/venv), CONFIGS
# (small,pusht), WEIGHTS (f32,f16,i8), RUNS (timed runs per measurement, small config; 100),
# PUSHT_RUNS (full size; 10), WARMUP (3), WORK (scratch; ${TMPDIR:-/tmp}/wrist-compare: ~3 GB
# with pusht), OUT (JSON; $WORK/results.json).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
venv="${WRIST_COMPARE_VENV:-$HOME/.cache/wrist-compare/venv}"
[ -x "$venv/bin/python" ] || { echo "no venv at $venv: run benches/compare/setup.sh first" >&2; exit 2; }
work="${WORK:-${TMPDIR:-/tmp}/wrist-compare}"
(cd "$root" && cargo build --release -p wrist-convert --bin wrist -p wrist-benches --bin wrist-time)
# One thread everywhere (PyTorch is also told so in compare.py; these keep BLAS/OpenMP pools at 1).
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
exec "$venv/bin/python" "$here/compare.py" \
  --configs "${CONFIGS:-small,pusht}" --weights "${WEIGHTS:-f32,f16,i8}" \
  --runs "${RUNS:-100}" --pusht-runs "${PUSHT_RUNS:-10}" --warmup "${WARMUP:-3}" \
  --work "$work" --bin "$root/target/release" ${OUT:+--out "$OUT"} "$@"
