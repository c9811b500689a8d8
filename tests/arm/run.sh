#!/usr/bin/env bash
# Runs the ARM checks inside the root tests/arm/setup.sh made: the runtime's tests built for
# aarch64-unknown-linux-gnu with Debian's rustc and run under qemu-aarch64 (user mode).
#
#   bash tests/arm/setup.sh && bash tests/arm/run.sh [cargo test args...]
#   WRIST_ARM_CARGO=build bash tests/arm/run.sh [cargo build args...]   # another cargo command
#
# The repository is bind-mounted into the root at /work/wrist; builds go to target/arm/ (Debian's
# rustc is not the host's, so it gets its own target directory). Needs root.
set -euo pipefail
repo=$(cd "$(dirname "$0")/../.." && pwd)
root=${WRIST_ARM_ROOT:-$HOME/.cache/wrist-arm/sid}
[ -f "$root/.wrist-ready" ] || { echo "arm run: no ready root at $root: run tests/arm/setup.sh first" >&2; exit 1; }
# one ARM check at a time per root (they share its mounts and target directory)
exec 9>"$root/.wrist-lock"
flock 9
mkdir -p "$root/work/wrist" "$root/work/cargo-home"
mountpoint -q "$root/work/wrist" || mount --bind "$repo" "$root/work/wrist"
mountpoint -q "$root/proc" || mount -t proc proc "$root/proc"
cleanup() { umount "$root/work/wrist" 2>/dev/null || true; umount "$root/proc" 2>/dev/null || true; }
trap cleanup EXIT
# cargo inside the root verifies the Rust package registry with the host's CA bundle (the root's own does not
# verify the registry's chain here)
cp /etc/ssl/certs/ca-certificates.crt "$root/etc/wrist-host-ca.crt"
t=aarch64-unknown-linux-gnu
args=("$@")
[ ${#args[@]} -gt 0 ] || args=(-p wrist-runtime --lib)
chroot "$root" env HOME=/work CARGO_HOME=/work/cargo-home CARGO_HTTP_CAINFO=/etc/wrist-host-ca.crt \
  CARGO_TARGET_DIR=/work/wrist/target/arm \
  CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc \
  CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER="qemu-aarch64 -L /usr/aarch64-linux-gnu" \
  bash -c "cd /work/wrist && rustc --version && cargo ${WRIST_ARM_CARGO:-test} --release --target $t ${args[*]}"
