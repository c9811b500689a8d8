#!/usr/bin/env bash
# Instruction counts of wrist's kernels on aarch64, NEON path against portable path, under
# qemu-system-aarch64 with a TCG plugin (tests/arm/insn-count/insn_count.c). Speed cannot be
# measured under emulation; instruction counts can (QEMU counts what the guest executes, not
# how long real hardware would take: wall-clock figures need ARM hardware).
#
#   bash tests/arm/setup.sh && bash tests/arm/count.sh [down_dims]     # default 64,128,256
#
# Steps: blobs (f32, f16, calibrated i8) of an untrained policy made on the host with `wrist
# synth` + `wrist convert`; the counting program (tests/arm/insn-count) built for
# aarch64-unknown-linux-gnu, statically linked, inside the ARM root; an initramfs holding it as
# /init with the blobs; Debian's arm64 cloud kernel (downloaded into the root once); the plugin
# built with the host's C compiler; one boot of `qemu-system-aarch64 -M virt -cpu cortex-a72`.
# Prints one table row per blob, path and measurement; writes target/arm/count/counts.tsv.
# Needs root (chroot).
set -euo pipefail
repo=$(cd "$(dirname "$0")/../.." && pwd)
root=${WRIST_ARM_ROOT:-$HOME/.cache/wrist-arm/sid}
dims=${1:-64,128,256}
die() { echo "arm count: $*" >&2; exit 1; }
[ -f "$root/.wrist-ready" ] || die "no ready root at $root: run tests/arm/setup.sh first"
out=$repo/target/arm/count
mkdir -p "$out/blobs"

# 1. blobs, on the host
wrist() { (cd "$repo" && cargo run --release -q -p wrist-convert --bin wrist -- "$@"); }
if [ ! -f "$out/blobs/$dims.done" ]; then
  rm -rf "$out/blobs" "$out/ckpt" && mkdir -p "$out/blobs"
  echo "arm count: blobs for down_dims $dims"
  wrist synth --out "$out/ckpt" --down-dims "$dims" --seed 1 >/dev/null
  wrist convert "$out/ckpt" -o "$out/blobs/a-f32.blob" >/dev/null
  wrist convert "$out/ckpt" -o "$out/blobs/b-f16.blob" --weights f16 >/dev/null
  wrist convert "$out/ckpt" -o "$out/blobs/c-i8.blob" --weights i8 \
    --calibrate "$repo/tests/fixtures/calib/pusht-traj64.safetensors" >/dev/null
  touch "$out/blobs/$dims.done"
fi

# 2. the plugin, with the host's compiler (it is loaded by the root's x86_64 QEMU)
cc -shared -fPIC -O2 -Wall -o "$out/libinsn_count.so" "$repo/tests/arm/insn-count/insn_count.c" \
  || die "cannot build the plugin (needs a C compiler)"

exec 9>"$root/.wrist-lock"
flock 9
# 3. the kernel, once: Debian's arm64 cloud kernel image (virt machine drivers built in)
kdir=$root/opt/wrist-kernel
if ! ls "$kdir"/vmlinuz* >/dev/null 2>&1; then
  echo "arm count: downloading Debian's arm64 cloud kernel into $kdir"
  mkdir -p "$kdir/x"
  pkg=$(chroot "$root" apt-cache search --names-only '^linux-binary-unsigned-.*-cloud-arm64$' | awk '{print $1}' | sort -V | tail -1)
  [ -n "$pkg" ] || die "no linux-binary-unsigned-*-cloud-arm64 package in the root's suite"
  chroot "$root" bash -c "cd /opt/wrist-kernel && apt-get download -q $pkg:arm64" >/dev/null 2>&1 || die "cannot download $pkg"
  for f in "$kdir"/*.deb; do dpkg-deb -x "$f" "$kdir/x" 2>/dev/null || chroot "$root" dpkg -x "/opt/wrist-kernel/$(basename "$f")" /opt/wrist-kernel/x; done
  k=$(find "$kdir/x" -name 'vmlinuz*' | head -1)
  [ -n "$k" ] || die "no vmlinuz in $pkg"
  cp "$k" "$kdir/vmlinuz"
fi

# 4. the counting program, static, inside the root
mkdir -p "$root/work/wrist" "$root/work/cargo-home"
mountpoint -q "$root/work/wrist" || { mount --bind "$repo" "$root/work/wrist"; mounted_repo=1; }
mountpoint -q "$root/proc" || { mount -t proc proc "$root/proc"; mounted_proc=1; }
cleanup() {
  [ -z "${mounted_repo:-}" ] || umount "$root/work/wrist" 2>/dev/null || true
  [ -z "${mounted_proc:-}" ] || umount "$root/proc" 2>/dev/null || true
}
trap cleanup EXIT
cp /etc/ssl/certs/ca-certificates.crt "$root/etc/wrist-host-ca.crt"
t=aarch64-unknown-linux-gnu
chroot "$root" env HOME=/work CARGO_HOME=/work/cargo-home CARGO_HTTP_CAINFO=/etc/wrist-host-ca.crt \
  CARGO_TARGET_DIR=/work/wrist/target/arm/count/build \
  CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc \
  RUSTFLAGS="-C target-feature=+crt-static" \
  bash -c "cd /work/wrist/tests/arm/insn-count && cargo build -q --release --target $t" \
  || die "building the counting program failed"
bin=$out/build/$t/release/wrist-insn-count

# 5. the initramfs: /init, /dev/console, /blobs/*.blob (newc cpio, written without mknod)
python3 - "$bin" "$out/blobs" "$out/initramfs.cpio" <<'EOF'
import os, sys
init, blobs, dest = sys.argv[1:4]
entries = [("dev", 0o040755, b"", 0, 0), ("dev/console", 0o020600, b"", 5, 1),
           ("blobs", 0o040755, b"", 0, 0), ("init", 0o100755, open(init, "rb").read(), 0, 0)]
for n in sorted(os.listdir(blobs)):
    if n.endswith(".blob"):
        entries.append(("blobs/" + n, 0o100644, open(os.path.join(blobs, n), "rb").read(), 0, 0))
entries.append(("TRAILER!!!", 0, b"", 0, 0))
with open(dest, "wb") as f:
    for ino, (name, mode, data, rmaj, rmin) in enumerate(entries, 1):
        nm = name.encode() + b"\0"
        fields = [ino, mode, 0, 0, 1, 0, len(data), 0, 0, rmaj, rmin, len(nm), 0]
        hdr = b"070701" + b"".join(b"%08x" % v for v in fields)
        f.write(hdr + nm + b"\0" * ((4 - (len(hdr) + len(nm)) % 4) % 4))
        f.write(data + b"\0" * ((4 - len(data) % 4) % 4))
EOF

# 6. one boot, counted
cp "$out/libinsn_count.so" "$root/tmp/wrist-insn-count.so"
cp "$out/initramfs.cpio" "$root/tmp/wrist-initramfs.cpio"
rm -f "$root/tmp/wrist-plugin.log"
echo "arm count: booting qemu-system-aarch64 (virt, cortex-a72) with the plugin"
start=$(date +%s)
timeout 1800 chroot "$root" qemu-system-aarch64 -M virt -cpu cortex-a72 -m 2G -nographic -no-reboot \
  -kernel /opt/wrist-kernel/vmlinuz -initrd /tmp/wrist-initramfs.cpio \
  -append "console=ttyAMA0 quiet rdinit=/init panic=-1" \
  -plugin /tmp/wrist-insn-count.so -d plugin -D /tmp/wrist-plugin.log >"$out/console.log" 2>&1 \
  || die "qemu failed (see $out/console.log)"
echo "arm count: qemu ran $(( $(date +%s) - start )) s"
cp "$root/tmp/wrist-plugin.log" "$out/plugin.log"
grep -a "count error" "$out/console.log" && die "the counting program failed"
grep -aq "count done" "$out/console.log" || die "the counting program did not finish (see $out/console.log)"

# 7. pair the program's labels with the plugin's marks (two marks per measurement)
tr -d '\r' <"$out/console.log" | grep -a -E '^count [^ ]+ [^ ]+ [a-z_]+$' | awk '{print $2"\t"$3"\t"$4}' >"$out/labels.tsv"
grep '^wrist-mark' "$out/plugin.log" | awk '{print $3}' >"$out/marks.txt"
paste "$out/labels.tsv" <(awk 'NR%2==1{a=$1} NR%2==0{print $1-a}' "$out/marks.txt") >"$out/counts.tsv"
[ "$(wc -l <"$out/labels.tsv")" = "$(wc -l <"$out/counts.tsv")" ] && [ -s "$out/counts.tsv" ] || die "labels and marks do not pair"
echo "blob	path	what	instructions	portable/neon"
awk -F'\t' '{k=$1"\t"$3; if ($2=="Portable") p[k]=$4; else n[k]=$4; row[NR]=$1"\t"$2"\t"$3; v[NR]=$4; key[NR]=k; path[NR]=$2}
  END {for (i=1;i<=NR;i++) {k=key[i]; printf "%s\t%.0f", row[i], v[i]; if (path[i]=="Neon" && n[k]>0) printf "\t%.2f", p[k]/n[k]; printf "\n"}}' "$out/counts.tsv"
grep -a '^result' "$out/console.log" | tr -d '\r'
