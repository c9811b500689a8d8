#!/usr/bin/env bash
# The Cortex-M check: builds the firmware image firmware-sim/cortex-m (thumbv7em-none-eabihf,
# core from rust-src, cortex-m-rt, defmt over semihosting) inside the root tests/arm/setup.sh
# made, boots it on QEMU's mps2-an500 board (a Cortex-M7) and compares the actions it prints bit
# for bit with the host runtime's portable path on the same blob and fixed inputs. Also boots it
# once with the blob unsigned, which it must refuse with the runtime's typed error (exit 1).
#
#   bash tests/arm/setup.sh && bash tests/arm/cortex-m.sh
#
# On the host (x86_64, the workspace's toolchain): the `wrist` CLI makes the policy (the kind of
# wrist_tests::tiny_checkpoint: untrained Push-T, down_dims 8,16, seed 3, DDIM 4 steps) with i8
# weights (its f32 form is 45 MB: the ResNet18 trunk; i8 is 11.3 MB and fits the board's 16 MB
# PSRAM, where the image keeps it) and signs it with the test key; the example
# `wrist-tests/firmware_actions` computes the reference actions. Inside the root: Debian's
# rustc builds the image and tests/arm/defmt-lines (the defmt decoder), and qemu-system-arm runs
# it. Everything it writes goes to target/cortex-m/. Needs root (mount, chroot).
set -euo pipefail
repo=$(cd "$(dirname "$0")/../.." && pwd)
root=${WRIST_ARM_ROOT:-$HOME/.cache/wrist-arm/sid}
qemu_timeout=${WRIST_QEMU_TIMEOUT:-600}
die() { echo "cortex-m: $*" >&2; exit 1; }
[ "$(id -u)" = 0 ] || die "needs root (mount and chroot)"
[ -f "$root/.wrist-ready" ] || die "no ready root at $root: run tests/arm/setup.sh first"
chroot "$root" test -x /usr/bin/arm-none-eabi-ld || die "the root lacks binutils-arm-none-eabi: run tests/arm/setup.sh again"
out=$repo/target/cortex-m
mkdir -p "$out"
now() { date +%s.%N; }
secs() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.1f", b - a }'; }

# --- host: the policy blob and the reference actions -------------------------------------------
echo "cortex-m: host: building wrist and the reference (portable path)"
(cd "$repo" && cargo build --release -q -p wrist-convert --bin wrist -p wrist-tests --example firmware_actions)
wrist=$repo/target/release/wrist
rm -rf "$out/checkpoint"
"$wrist" synth --out "$out/checkpoint" --down-dims 8,16 --seed 3 >/dev/null
"$wrist" convert "$out/checkpoint" -o "$out/unsigned.blob" --ddim-steps 4 --weights i8 --uncalibrated --winograd none >/dev/null
cp "$out/unsigned.blob" "$out/policy.blob"
"$wrist" sign "$out/policy.blob" --key "$repo/firmware-sim/image/test.key" --counter 1 >/dev/null
"$wrist" inspect "$out/policy.blob" --trust "$repo/firmware-sim/image/trusted.pub" >"$out/inspect.txt"
"$repo/target/release/examples/firmware_actions" "$out/policy.blob" >"$out/host-actions.txt"
echo "cortex-m: policy $(stat -c %s "$out/policy.blob") bytes (i8, signed), $(grep -c '^action ' "$out/host-actions.txt") reference steps"

# --- inside the root: build, boot, decode ------------------------------------------------------
# one ARM check at a time per root (they share its mounts and target directories)
exec 9>"$root/.wrist-lock"
flock 9
mkdir -p "$root/work/wrist" "$root/work/cargo-home"
mounted=()
if ! mountpoint -q "$root/work/wrist"; then mount --bind "$repo" "$root/work/wrist"; mounted+=("$root/work/wrist"); fi
if ! mountpoint -q "$root/proc"; then mount -t proc proc "$root/proc"; mounted+=("$root/proc"); fi
cleanup() { for m in "${mounted[@]}"; do umount "$m" || true; done; }
trap cleanup EXIT
cp /etc/ssl/certs/ca-certificates.crt "$root/etc/wrist-host-ca.crt"
in_root() {
  chroot "$root" env HOME=/work CARGO_HOME=/work/cargo-home CARGO_HTTP_CAINFO=/etc/wrist-host-ca.crt \
    ${CARGO_BUILD_JOBS:+CARGO_BUILD_JOBS=$CARGO_BUILD_JOBS} RUSTC_BOOTSTRAP=1 bash -c "$1"
}
elf=firmware-sim/cortex-m/target/thumbv7em-none-eabihf/release/wrist-cortex-m
build_image() { # $1: blob (relative to the repository)
  in_root "cd /work/wrist/firmware-sim/cortex-m && WRIST_POLICY_BLOB=/work/wrist/$1 cargo build --release -q -Zbuild-std=core"
}
boot() { # $1: name; the stream goes to $out/$1.defmt, the decoded lines to $out/$1.txt; returns QEMU's status
  local rc=0
  cp "$repo/$elf" "$out/$1.elf"
  in_root "timeout $qemu_timeout qemu-system-arm -M mps2-an500 -cpu cortex-m7 -display none -monitor none -serial none \
    -semihosting-config enable=on,target=native -kernel /work/wrist/target/cortex-m/$1.elf \
    >/work/wrist/target/cortex-m/$1.defmt" || rc=$?
  in_root "/work/wrist/tests/arm/defmt-lines/target/release/defmt-lines /work/wrist/target/cortex-m/$1.elf \
    /work/wrist/target/cortex-m/$1.defmt" >"$out/$1.txt" || die "$1: the defmt stream does not decode"
  return $rc
}

echo "cortex-m: root: $(in_root 'rustc --version'), $(in_root 'qemu-system-arm --version | head -1')"
echo "cortex-m: root: building the defmt decoder (tests/arm/defmt-lines)"
in_root "cd /work/wrist/tests/arm/defmt-lines && cargo build --release -q"

echo "cortex-m: refusal: the image with the unsigned blob"
t_u=$(now)
build_image target/cortex-m/unsigned.blob
echo "cortex-m: built in $(secs "$t_u" "$(now)") s (the first build also builds core and the dependencies)"
rc=0; boot unsigned || rc=$?
sed 's/^/  | /' "$out/unsigned.txt"
[ "$rc" = 1 ] || die "unsigned blob: QEMU exited $rc, want 1"
grep -qx 'error: Unsigned' "$out/unsigned.txt" || die "unsigned blob: no 'error: Unsigned' line"
grep -q '^action ' "$out/unsigned.txt" && die "unsigned blob: it ran anyway"

echo "cortex-m: building the image (thumbv7em-none-eabihf, -Zbuild-std=core)"
t0=$(now)
build_image target/cortex-m/policy.blob
t1=$(now)
echo "cortex-m: booting it: qemu-system-arm -M mps2-an500 (timeout ${qemu_timeout}s)"
rc=0; boot image || rc=$?
t2=$(now)
sed 's/^/  | /' "$out/image.txt"
[ "$rc" = 0 ] || die "the image exited with $rc (124: timed out)"

# "action 3 [43f62515, 43add415]" -> "action 3 43f62515 43add415"
grep '^action ' "$out/image.txt" | sed -E 's/[][,]//g; s/0x//g' >"$out/image-actions.txt"
if ! diff -u "$out/host-actions.txt" "$out/image-actions.txt"; then
  die "the Cortex-M actions differ from the host's portable path (above: - host, + image)"
fi
echo "cortex-m: $(wc -l <"$out/image-actions.txt") steps of actions bit-identical to the host's portable path"

in_root "arm-none-eabi-size -A /work/wrist/target/cortex-m/image.elf" >"$out/size.txt"
awk '
  $1 == ".vector_table" || $1 == ".text" || $1 == ".rodata" { code += $2 }
  $1 == ".policy" { blob = $2 }
  $1 == ".data" { data = $2 }
  $1 == ".bss" || $1 == ".uninit" { bss += $2 }
  END {
    printf "cortex-m: flash %d bytes (code+rodata %d, .data image %d, policy %d)\n", code + data + blob, code, data, blob
    printf "cortex-m: RAM %d bytes of statics (.data %d, .bss+.uninit %d incl. the arena) + the stack\n", data + bss, data, bss
  }' "$out/size.txt"
grep -h '^stack high-water\|^blob ' "$out/image.txt" | sed 's/^/cortex-m: /'
echo "cortex-m: image build $(secs "$t0" "$t1") s, QEMU run $(secs "$t1" "$t2") s; outputs in $out"
echo "cortex-m: passed"
