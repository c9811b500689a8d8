#!/usr/bin/env bash
# Constant-time check: the instruction count (callgrind Ir) of one chunk must not depend on the
# inputs. Runs `wrist-time --once --seed S` (one predict_chunk: n_obs_steps frames encoded + the
# DDIM loop, on frames/states/noise derived from S) under valgrind's callgrind for several seeds,
# counting only inside `wrist_time_measured_chunk` (--toggle-collect), and prints each seed's Ir
# and whether they are all identical. Also prints the whole-process totals (blob load, checksum
# and input generation included; those are input-independent too, by construction).
#
#   benches/compare/constant_time.sh                       # small config (64,128,256), f32, seeds 1 2 3
#   SEEDS="1 7 42" WEIGHTS=i8 DOWN_DIMS=64,128,256 benches/compare/constant_time.sh
#   BLOB=path/to.blob benches/compare/constant_time.sh     # any existing blob
#   REUSE=1 benches/compare/constant_time.sh              # re-read the callgrind files of a previous run
#
# Where the chunk counts differ, it lists the functions whose self Ir differs between seeds
# (callgrind_annotate + python3), i.e. where the data-dependent paths are.
#
# Needs valgrind. A small-config chunk takes ~1-3 min per seed under callgrind with the
# portable kernels. Exit status: 0 identical, 1 different, 2 setup error.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
SEEDS="${SEEDS:-1 2 3}"
WEIGHTS="${WEIGHTS:-f32}"
DOWN_DIMS="${DOWN_DIMS:-64,128,256}"
work="${WORK:-${TMPDIR:-/tmp}/wrist-constant-time}"
command -v valgrind >/dev/null || { echo "valgrind not found (apt-get install valgrind)" >&2; exit 2; }
mkdir -p "$work"
(cd "$root" && cargo build --release -p wrist-convert --bin wrist -p wrist-benches --bin wrist-time >&2)
bin="$root/target/release"
if [ -z "${BLOB:-}" ]; then
  ck="$work/ckpt-${DOWN_DIMS//,/-}"
  [ -f "$ck/model.safetensors" ] || "$bin/wrist" synth --out "$ck" --down-dims "$DOWN_DIMS" >&2
  BLOB="$work/${DOWN_DIMS//,/-}-$WEIGHTS.blob"
  [ -f "$BLOB" ] || "$bin/wrist" convert "$ck" -o "$BLOB" --ddim-steps 10 --weights "$WEIGHTS" >&2
fi
echo "blob: $BLOB"
echo "valgrind: $(valgrind --version)"
declare -a chunk_ir total_ir
i=0
for s in $SEEDS; do
  for mode in chunk total; do
    out="$work/callgrind.$mode.$s.out"
    extra=()
    [ "$mode" = chunk ] && extra=(--toggle-collect=wrist_time_measured_chunk)
    if [ -n "${REUSE:-}" ] && [ -f "$out" ]; then
      res="(reused $out)"
    else
      res="$(valgrind --tool=callgrind --callgrind-out-file="$out" "${extra[@]}" \
        "$bin/wrist-time" --blob "$BLOB" --once --seed "$s" 2>"$work/valgrind.$mode.$s.log")"
    fi
    ir="$(grep -m1 '^summary:' "$out" | awk '{print $2}')"
    [ -n "$ir" ] || ir="$(grep -m1 '^totals:' "$out" | awk '{print $2}')"
    if [ "$mode" = chunk ]; then chunk_ir[i]="$ir"; echo "seed $s: chunk Ir $ir   output $res"; else total_ir[i]="$ir"; echo "seed $s: whole process Ir $ir"; fi
  done
  i=$((i + 1))
done
same() { local first="$1"; shift; for v in "$@"; do [ "$v" = "$first" ] || return 1; done; }
status=0
if same "${chunk_ir[@]}"; then echo "chunk Ir identical across seeds: ${chunk_ir[0]}"; else
  lo="$(printf '%s\n' "${chunk_ir[@]}" | sort -n | head -1)"; hi="$(printf '%s\n' "${chunk_ir[@]}" | sort -n | tail -1)"
  echo "chunk Ir DIFFERS across seeds: min $lo max $hi (spread $((hi - lo)), $(awk -v a="$lo" -v b="$hi" 'BEGIN{printf "%.3g", (b-a)/a*100}') %)"
  status=1
  files=(); for s in $SEEDS; do files+=("$work/callgrind.chunk.$s.out"); done
  echo "functions whose Ir differs between seeds (self Ir per seed):"
  python3 - "${files[@]}" <<'PY'
import re, subprocess, sys
def per_function(path):
    out = subprocess.run(["callgrind_annotate", "--threshold=100", path],
                         capture_output=True, text=True, check=True).stdout
    d = {}
    for line in out.splitlines():
        m = re.match(r"\s*([\d,]+) \([^)]*\)\s+(\S+?):(\S.*?)(?: \[.*\])?$", line)
        if m and "PROGRAM TOTALS" not in line and "/" in m.group(2):
            fn = m.group(3).split(" (")[0]
            d[fn] = d.get(fn, 0) + int(m.group(1).replace(",", ""))
    return d
ds = [per_function(p) for p in sys.argv[1:]]
rows = [(fn, [d.get(fn, 0) for d in ds]) for fn in sorted(set().union(*ds))]
rows = [r for r in rows if len(set(r[1])) > 1]
rows.sort(key=lambda r: -(max(r[1]) - min(r[1])))
for fn, v in rows[:15]:
    print(f"  {max(v) - min(v):>10}  {fn}  {v}")
if not rows:
    print("  (none at function level: the difference is in the call-graph edges)")
PY
fi
if same "${total_ir[@]}"; then echo "whole-process Ir identical across seeds: ${total_ir[0]}"; else echo "whole-process Ir differs across seeds: ${total_ir[*]}"; fi
exit $status
