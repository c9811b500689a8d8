#!/usr/bin/env bash
# Sets up the cross environment for the ARM checks, from nothing, outside the repository: a
# Debian-unstable root made with debootstrap, holding rustc/cargo (Debian's), the aarch64
# standard library for that rustc, the aarch64 cross linker, qemu-user (aarch64 Linux binaries
# on this x86_64 host), rust-src (core for bare-metal targets) and qemu-system-arm (Cortex-M
# boards), and binutils-arm-none-eabi (the Cortex-M image's linker and size). Idempotent: a
# finished root is reused (marker file) and gets packages added to the list since; a half-made
# one is completed.
#
#   bash tests/arm/setup.sh            # root in $WRIST_ARM_ROOT (default ~/.cache/wrist-arm/sid)
#
# Needs root (debootstrap, chroot) and a Debian package mirror (the host's, see below). The host stays untouched except
# for the debootstrap package itself.
set -euo pipefail
root=${WRIST_ARM_ROOT:-$HOME/.cache/wrist-arm/sid}
# The Debian mirror: $WRIST_ARM_MIRROR, else the host's own apt configuration (the first main
# archive URI in /etc/apt/sources.list.d/*.sources or a `deb` line of /etc/apt/sources.list*;
# security and third-party archives skipped)
host_mirror() {
  local f
  for f in /etc/apt/sources.list.d/*.sources; do
    [ -f "$f" ] || continue
    awk '/^URIs:/ { for (i = 2; i <= NF; i++) print $i }' "$f"
  done
  for f in /etc/apt/sources.list /etc/apt/sources.list.d/*.list; do
    [ -f "$f" ] || continue
    awk '$1 == "deb" { for (i = 2; i <= NF; i++) if ($i !~ /^\[/) { print $i; break } }' "$f"
  done
}
mirror=${WRIST_ARM_MIRROR:-$(host_mirror | grep -E '/debian/?$' | head -1 || true)}
packages="rustc cargo libstd-rust-dev:arm64 gcc-aarch64-linux-gnu libc6-dev-arm64-cross qemu-user rust-src qemu-system-arm ca-certificates binutils-arm-none-eabi"

die() { echo "arm setup: $*" >&2; exit 1; }
[ "$(id -u)" = 0 ] || die "needs root (debootstrap and chroot)"
[ -n "$mirror" ] || die "no Debian mirror in the host's apt configuration: set WRIST_ARM_MIRROR"
missing() { # the packages of $packages not installed in the root
  for p in $packages; do
    chroot "$root" dpkg-query -W -f='${Status}\n' "$p" 2>/dev/null | grep -q '^install ok installed$' || echo "$p"
  done
}
if [ -f "$root/.wrist-ready" ]; then
  # a root made before a package joined the list gets the new ones
  new=$(missing | tr '\n' ' ')
  if [ -n "${new// /}" ]; then
    echo "arm setup: $root is ready but lacks: $new; installing them"
    chroot "$root" env DEBIAN_FRONTEND=noninteractive apt-get -q -o Acquire::Check-Valid-Until=false update >/dev/null \
      || die "apt-get update failed inside $root"
    # shellcheck disable=SC2086
    chroot "$root" env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends $new >"$root.apt.log" 2>&1 \
      || die "package installation failed; see $root.apt.log"
  fi
  echo "arm setup: $root is ready ($(chroot "$root" rustc --version))"
  exit 0
fi
if ! command -v debootstrap >/dev/null 2>&1; then
  echo "arm setup: installing debootstrap on the host"
  apt-get install -y -q debootstrap >/dev/null || die "cannot install debootstrap (is Debian's mirror reachable?)"
fi
mkdir -p "$root"
if [ ! -x "$root/usr/bin/apt-get" ] || [ ! -f "$root/.wrist-bootstrapped" ]; then
  echo "arm setup: debootstrap --variant=minbase sid $root ($mirror)"
  debootstrap --variant=minbase sid "$root" "$mirror" >"$root.debootstrap.log" 2>&1 \
    || die "debootstrap failed; see $root.debootstrap.log"
  touch "$root/.wrist-bootstrapped"
fi
in_root() { chroot "$root" env DEBIAN_FRONTEND=noninteractive "$@"; }
in_root dpkg --add-architecture arm64
# the suite's Release file reads as expired on machines with an old snapshot clock
in_root apt-get -q -o Acquire::Check-Valid-Until=false update >/dev/null || die "apt-get update failed inside $root"
echo "arm setup: installing $packages"
# shellcheck disable=SC2086
in_root apt-get install -y -q --no-install-recommends $packages >"$root.apt.log" 2>&1 \
  || die "package installation failed; see $root.apt.log"
touch "$root/.wrist-ready"
echo "arm setup: ready: $(in_root rustc --version), $(in_root qemu-aarch64 --version | head -1)"
