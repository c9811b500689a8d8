#!/usr/bin/env bash
# Regenerates README.md's tour (the text between its `tour:begin` and `tour:end` markers) in one
# run, so that every output in it comes from the same machine, day and commit:
#
#   bash docs/tour.sh            # rewrites README.md's tour; ~2 minutes after a release build
#   bash docs/tour.sh --print    # prints the tour instead
#
# It builds the `wrist` CLI, the main job and the firmware image, then runs in a temporary folder:
# synth → convert (f32, calibrated i8) → inspect → keygen/sign/trust → the main job (trained
# policy, then the untrained image policy) → the firmware image on signed and foreign blobs.
set -euo pipefail
cd "$(dirname "$0")/.."
repo=$PWD
mode=${1:-write}

cargo build --release -q -p wrist-convert -p firmware-sim
(cd firmware-sim/image && cargo build --release -q)
image=$repo/firmware-sim/image/target/x86_64-unknown-linux-gnu/release/wrist-firmware-image
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
export PATH="$repo/target/release:$(dirname "$image"):$PATH"

tour=$work/tour.md
say() { printf '%s\n' "$@" >>"$tour"; }
# `show CMD [FILTER]`: the command as typed, then its output (through FILTER, a shell pipeline
# stage, when given), in a console block of its own or appended to the open one
show() {
  local cmd=$1 filter=${2:-cat}
  say "\$ $cmd"
  (cd "$work" && bash -c "$cmd" 2>&1 | bash -c "$filter") >>"$tour" || true
}
open_block() { say '```console'; }
# a 64-digit key id shown by its first 16 digits
shorten_keys="sed -E 's/key ([0-9a-f]{16})[0-9a-f]{48}/key \\1…/'"
close_block() { say '```' ''; }

commit=$(git rev-parse --short HEAD)
dirty=$(git diff --quiet HEAD -- . ':!README.md' || echo ", uncommitted changes")
cpu=$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ *//')
family=$(grep -m1 'cpu family' /proc/cpuinfo | cut -d: -f2 | tr -d ' ')
model=$(grep -m1 '^model' /proc/cpuinfo | grep -v name | cut -d: -f2 | tr -d ' ')
cores=$(nproc)

cp -r "$repo/tests/fixtures/calib/pusht-traj64.safetensors" "$work/calib.safetensors"
cp "$repo/firmware-sim/image/test.key" "$work/device-test.key"

say "Every output below is from one run of \`bash docs/tour.sh\` on $(date -u +%Y-%m-%d), a $cores-core" \
  "$cpu (CPU family $family model $model), commit $commit$dirty; the kernel path is the one the" \
  "main job names."
say ""
say "**1. Convert your LeRobot checkpoint.** Point \`wrist convert\` at the \`pretrained_model/\` folder" \
  "LeRobot's \`save_pretrained()\` wrote (here an untrained one from \`wrist synth\`, the same format;" \
  "\`wrist\` is \`target/release/wrist\`). For i8 weights, give calibration frames (a LeRobot v3.0" \
  "dataset folder, or safetensors with \`obs.image\` and \`obs.state\`); \`wrist verify\` measures what" \
  "quantisation costs ([quantisation.md](docs/quantisation.md)), [cli.md](docs/cli.md) lists every option:"
say ""
open_block
show "wrist synth --out ckpt --down-dims 64,128,256 --seed 1"
show "wrist convert ckpt -o small-f32.blob"
show "wrist convert ckpt -o small-i8.blob --weights i8 --calibrate calib.safetensors"
close_block
say "**2. Inspect it**: config, bytes per stage, the arena the runtime needs, the MACs (excerpt):"
say ""
open_block
show "wrist inspect small-i8.blob" "grep -E '^(wrist policy blob|config:|  unet down_dims|  sampler|arena:|MACs per)'"
close_block
say "**3. Sign it**, so that a device runs only your policies and never an older one: a security" \
  "counter (the device refuses blobs below the minimum it stores) and a policy identity" \
  "([signing.md](docs/signing.md)):"
say ""
open_block
show "wrist keygen --out owner" "head -1"
show "wrist sign small-i8.blob --key owner.key --counter 1 --policy-id pusht-small" "$shorten_keys"
show "wrist inspect small-i8.blob --trust owner.pub --min-counter 2 | tail -1"
close_block
say "**4. Run the main job** (\`cargo run --release\`): the Push-T simulator driven by the trained" \
  "environment-state policy committed at [\`models/pusht-state/\`](models/README.md) on the no_std" \
  "runtime, one \`select_action\` per 100 ms control step; \`--blob\` runs your own, \`--weights f16|i8\`" \
  "its quantised blobs, \`--report\`, \`--gif\`, \`--plots\` write files:"
say ""
open_block
show "cargo run --release -q --manifest-path $repo/Cargo.toml -- --episodes 1" \
  "sed -e 's#$repo/firmware-sim/../##' | grep -v -E '^(driver:|  render|  sim step)'"
close_block
say "\`--policy untrained\` runs an **untrained** image policy (ResNet18 + UNet 64/128/256, f32, weights" \
  "from the deterministic generator) for the vision path's latency and memory; its coverage means" \
  "nothing (excerpt):"
say ""
open_block
show "cargo run --release -q --manifest-path $repo/Cargo.toml -- --policy untrained --episodes 1" \
  "grep -E '^(  encoder|  whole chunk|  control step|deadline|arena|heap)'"
close_block
# the command lines shown are the ones a user types at the repository root
sed -i "s#cargo run --release -q --manifest-path $repo/Cargo.toml --#cargo run --release --#" "$tour"
say "**5. The firmware image** (\`firmware-sim/image\`, \`#![no_std]\`, \`#![no_main]\`, no libc, links only" \
  "\`wrist-runtime\`) runs only blobs signed by the key it embeds (\`image/trusted.pub\`, the" \
  "repository's test key: put your \`owner.pub\` there for a real arm); its binary is" \
  "$(stat -c %s "$image") bytes, the Ed25519 and SHA-512 code included:"
say ""
open_block
show "wrist sign small-i8.blob --key device-test.key --counter 1 -o device.blob" "$shorten_keys"
show "wrist-firmware-image < device.blob" "sed -n '1,2p;\$p'"
show "wrist-firmware-image < small-i8.blob; echo \"exit \$?\""
close_block
sed -i "s#^\$ wrist-firmware-image#\$ firmware-sim/image/target/x86_64-unknown-linux-gnu/release/wrist-firmware-image#" "$tour"

if [ "$mode" = --print ]; then
  cat "$tour"
  exit 0
fi
python3 - "$tour" <<'EOF'
import re, sys
tour = open(sys.argv[1]).read()
readme = open("README.md").read()
begin, end = "<!-- tour:begin (bash docs/tour.sh writes this part) -->\n", "<!-- tour:end -->"
i, j = readme.index(begin) + len(begin), readme.index(end)
open("README.md", "w").write(readme[:i] + tour + readme[j:])
EOF
echo "tour: README.md rewritten ($(wc -l <"$tour") lines of tour)"
