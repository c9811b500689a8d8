#!/usr/bin/env bash
# The device-loop figures of docs/performance.md (threads, schedules, the budget planner), in one
# run on this machine, as markdown tables on stdout:
#
#   bash benches/device_loop.sh                # ~5 minutes on a 2-core machine
#   KEEP=/tmp/blobs bash benches/device_loop.sh   # keep (and reuse) the blobs there
#
# Blobs: an untrained small policy (down_dims 64/128/256) as f32, and a Push-T-size one
# (512/1024/2048) as calibrated i8 with DDIM 10 and with DDIM 8, all from `wrist synth --seed 1`.
# Every run: one 300-step episode (seed 100000) unless noted, 100 ms deadline, no expert comparison.
set -euo pipefail
cd "$(dirname "$0")/.."
repo=$PWD
cargo build --release -q -p wrist-convert -p firmware-sim
export PATH="$repo/target/release:$PATH"
dir=${KEEP:-$(mktemp -d)}
mkdir -p "$dir"
[ -n "${KEEP:-}" ] || trap 'rm -rf "$dir"' EXIT
calib=$repo/tests/fixtures/calib/pusht-traj64.safetensors
blob() { # name, down dims, convert options...
  local name=$1 dims=$2
  shift 2
  [ -f "$dir/$name.blob" ] && return
  [ -d "$dir/ckpt-$dims" ] || wrist synth --out "$dir/ckpt-$dims" --down-dims "$dims" --seed 1 >/dev/null
  wrist convert "$dir/ckpt-$dims" -o "$dir/$name.blob" "$@" >/dev/null
}
blob small-f32 64,128,256
blob pusht-i8 512,1024,2048 --weights i8 --calibrate "$calib"
blob pusht-i8-ddim8 512,1024,2048 --weights i8 --calibrate "$calib" --ddim-steps 8

# the main job's report → "field|field|…" of the figures the tables use
figures() {
  awk '
    /^  encoder, one frame/ { enc = $4 }
    /^  one denoising step/ { step = $4 }
    /^  whole chunk/ { chunk = $3 " / " $9 }
    /^  control step \(compute\)/ { ctl = $4 " / " $7 " / " $10 }
    /^deadline/ { miss = $4 " of " $7 }
    /^heap allocations during control/ { heap = $5 }
    /MACs per control step/ { plan = $0 }
    END { printf "%s|%s|%s|%s|%s|%s\n", enc, step, chunk, ctl, miss, heap }'
}
loop() { # blob, options...
  local b=$1
  shift
  firmware-sim --episodes 1 --no-expert-comparison --blob "$dir/$b.blob" "$@" 2>&1 | figures
}

cpu=$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ *//')
family=$(grep -m1 'cpu family' /proc/cpuinfo | cut -d: -f2 | tr -d ' ')
model=$(grep -m1 '^model' /proc/cpuinfo | grep -v name | cut -d: -f2 | tr -d ' ')
echo "$(date -u +%Y-%m-%d), $(nproc)-core $cpu (CPU family $family model $model), commit $(git rev-parse --short HEAD), \`bash benches/device_loop.sh\`; $(firmware-sim --episodes 1 --no-expert-comparison --blob "$dir/small-f32.blob" 2>&1 | grep -o 'kernel path [a-z0-9]*' | head -1)"
echo
echo "| policy | threads | encoder p50 | UNet step p50 | whole chunk p50 / max | control step p50 / p99 / max | misses at 100 ms | heap allocations |"
echo "|---|---|---|---|---|---|---|---|"
for t in 1 2; do
  IFS='|' read -r e s c k m h < <(loop small-f32 --threads $t)
  echo "| small f32 | $t | $e | $s | $c | $k | $m | $h |"
done
for t in 1 2; do
  IFS='|' read -r e s c k m h < <(loop pusht-i8 --threads $t)
  echo "| Push-T size calibrated i8 | $t | $e | $s | $c | $k | $m | $h |"
done
echo
echo "| policy | schedule (1 thread unless noted) | control step p50 / p99 / max | UNet step p50 | misses at 100 ms |"
echo "|---|---|---|---|---|"
row() { # label, schedule label, blob, options...
  local label=$1 sched=$2 b=$3
  shift 3
  IFS='|' read -r e s c k m h < <(loop "$b" "$@")
  echo "| $label | $sched | $k | $s | $m |"
}
row "small f32, DDIM 10" "synchronous" small-f32
row "small f32, DDIM 10" "chunk-ahead H 4, K 3" small-f32 --schedule chunk-ahead --threshold 4 --steps-per-tick 3
row "Push-T size i8, DDIM 10" "synchronous" pusht-i8
row "Push-T size i8, DDIM 10" "chunk-ahead H 4, K 3" pusht-i8 --schedule chunk-ahead --threshold 4 --steps-per-tick 3
row "Push-T size i8, DDIM 10" "chunk-ahead H 4, K 3, 2 threads" pusht-i8 --schedule chunk-ahead --threshold 4 --steps-per-tick 3 --threads 2
row "Push-T size i8, DDIM 8" "chunk-ahead H 4, K 2" pusht-i8-ddim8 --schedule chunk-ahead --threshold 4 --steps-per-tick 2
echo
echo "The budget planner (\`wrist plan pusht-i8.blob --threads T\`, calibrated i8, DDIM 10, 100 ms period):"
echo
for t in 1 2; do
  echo "- $t thread(s):"
  wrist plan "$dir/pusht-i8.blob" --threads $t 2>&1 | grep -E '^(costs|synchronous|chunk-ahead)' | sed 's/^/  - /'
done
echo
echo "In the loop (\`firmware-sim --episodes 3 --blob pusht-i8.blob --schedule chunk-ahead --auto-budget --first-action-waits --threads 2\`):"
echo
firmware-sim --episodes 3 --no-expert-comparison --blob "$dir/pusht-i8.blob" --schedule chunk-ahead \
  --auto-budget --first-action-waits --threads 2 2>&1 | grep -E 'budget|control step \(compute\)|^deadline' | sed 's/^ */- /'
