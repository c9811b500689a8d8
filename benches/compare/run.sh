#!/usr/bin/env bash
# wrist / ONNX Runtime / PyTorch side by side, one run on one machine (see README.md here).
#
#   benches/compare/setup.sh        # once: the Python reference venv, outside the repo
#   benches/compare/run.sh          # small + pusht, f32/f16/i8 blobs
#   CONFIGS=small RUNS=30 benches/compare/run.sh
#   THREADS=1,2 benches/compare/run.sh   # every runtime at 1 and at 2 threads, same run
#
# Environment: WRIST_COMPARE_VENV (default $HOME/.cache/wrist-compare/venv), CONFIGS
# (small,pusht), WEIGHTS (f32,f16,i8), RUNS (timed runs per measurement, small config; 100),
# PUSHT_RUNS (full size; 10), WARMUP (3), THREADS (comma list of thread counts; 1), WORK
# (scratch; ${TMPDIR:-/tmp}/wrist-compare: ~3 GB with pusht), OUT (JSON; $WORK/results.json).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
venv="${WRIST_COMPARE_VENV:-$HOME/.cache/wrist-compare/venv}"
[ -x "$venv/bin/python" ] || { echo "no venv at $venv: run benches/compare/setup.sh first" >&2; exit 2; }
work="${WORK:-${TMPDIR:-/tmp}/wrist-compare}"
threads="${THREADS:-1}"
[[ "$threads" =~ ^[1-9][0-9]*(,[1-9][0-9]*)*$ ]] || { echo "THREADS=$threads: expected a comma list of counts >= 1, e.g. 1,2" >&2; exit 2; }
max_threads="$(tr ',' '\n' <<<"$threads" | sort -n | tail -n 1)"
(cd "$root" && cargo build --release -p wrist-convert --bin wrist -p wrist-benches --bin wrist-time)
# The OpenMP/MKL pools may grow to the largest count asked for; compare.py sets PyTorch's count
# for each measurement (torch.set_num_threads(n), checked with torch.get_num_threads()). ORT has
# its own pool (intra_op_num_threads = n). OpenBLAS is only numpy's (the elementwise DDIM update
# of the ORT chunk): kept at 1.
export OMP_NUM_THREADS="$max_threads" MKL_NUM_THREADS="$max_threads" OPENBLAS_NUM_THREADS=1
exec "$venv/bin/python" "$here/compare.py" \
  --configs "${CONFIGS:-small,pusht}" --weights "${WEIGHTS:-f32,f16,i8}" \
  --runs "${RUNS:-100}" --pusht-runs "${PUSHT_RUNS:-10}" --warmup "${WARMUP:-3}" --threads "$threads" \
  --work "$work" --bin "$root/target/release" ${OUT:+--out "$OUT"} "$@"
