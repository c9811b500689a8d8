#!/usr/bin/env bash
# Seeds the fuzz corpora from real artefacts: blob headers of converted (untrained) policies,
# the golden cases' config.json files, and small safetensors files (processor statistics,
# model skeletons). Run from the repo root; needs the `wrist` binary (cargo build --release).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
wrist="$root/target/release/wrist"
[ -x "$wrist" ] || cargo build --release -q -p wrist-convert --manifest-path "$root/Cargo.toml"
c="$root/fuzz/corpus"
mkdir -p "$c/blob_header" "$c/policy_inference" "$c/config_json" "$c/safetensors_parse" "$c/signed_blob" "$c/policy_schedule" "$c/mp4_video" "$c/guard_faults"
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
header() { # blob → its postcard header + tensor table
  local n; n=$(od -An -tu4 -j12 -N4 "$1" | tr -d ' ')
  dd if="$1" of="$2" bs=1 skip=32 count="$n" status=none
}
i=0
for spec in "8,16:4" "8,16:10" "8:3" "16,32,64:2" "8,16,32,64:1"; do
  dims=${spec%%:*}; steps=${spec##*:}
  "$wrist" synth --out "$tmp/m$i" --down-dims "$dims" --seed 3 >/dev/null
  "$wrist" convert "$tmp/m$i" -o "$tmp/b$i.blob" --ddim-steps "$steps" >/dev/null
  header "$tmp/b$i.blob" "$c/blob_header/real_$i"
  cp "$c/blob_header/real_$i" "$c/policy_inference/real_$i"
  i=$((i + 1))
done
for f in "$root"/tests/fixtures/policy/*/pretrained_model/config.json; do
  cp "$f" "$c/config_json/$(basename "$(dirname "$(dirname "$f")")").json"
done
# small files only (processor statistics): skeletons share the format but are 25-30 KB of JSON,
# which slows the fuzzer tenfold
for f in "$root"/tests/fixtures/policy/*/pretrained_model/*.safetensors; do
  cp "$f" "$c/safetensors_parse/$(basename "$(dirname "$(dirname "$f")")")_$(basename "$f")"
done
# API call sequences (op byte, argument byte, …; see fuzz_targets/policy_schedule.rs): a few
# select_action calls under chunk-ahead by MACs, and a chunk advanced piecewise with an encoder
# run and a UNet step between the calls
printf '\x03\x00\x03\x01\x03\x02\x00\x01\x04\x00\x00\x00\x10\x00\x03\x00\x03\x01\x03\x02\x03\x00\x03\x01' >"$c/policy_schedule/seed_ahead_macs"
printf '\x04\x00\x05\x01\x00\x00\x20\x00\x07\x01\x05\x01\x00\x00\x20\x00\x06\x00\x05\x04' >"$c/policy_schedule/seed_piecewise"
# control-step sequences for the guard (settings bytes, then op/argument pairs; see
# fuzz_targets/guard_faults.rs): valid steps with a missing, a stale, a blank and a NaN step between
printf '\x03\x01\x01\x00\x00\x00\x00\x01\x01\x00\x02\x00\x00\x02\x03\x07\x05\x01\x00\x03\x00\x04' >"$c/guard_faults/seed_mixed"
# the LeRobot-written fixture videos (AV1 in MP4, 7–8 KB each)
for f in "$root"/tests/fixtures/video-dataset*/dataset/videos/*/chunk-000/file-000.mp4; do
  cp "$f" "$c/mp4_video/$(basename "$(dirname "$(dirname "$(dirname "$(dirname "$(dirname "$f")")")")")")_$(basename "$(dirname "$(dirname "$f")")").mp4"
done
echo "corpora: $(ls "$c"/* | wc -l) seed files in $c"
