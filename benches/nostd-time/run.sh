#!/usr/bin/env bash
# The no_std runtime with compile-time kernel dispatch: builds wrist-nostd-time alone (so the
# runtime has no `std` feature) with explicit target features, in its own target directory
# (the flags would otherwise rebuild the workspace's), then times BLOB.
#
#   benches/nostd-time/run.sh BLOB [RUNS]                      # AVX-512 (the default flags)
#   FEATURES=+avx2,+fma,+f16c benches/nostd-time/run.sh BLOB   # AVX2 path
#   FEATURES= benches/nostd-time/run.sh BLOB                   # portable path
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
features="${FEATURES-+avx512f,+avx512bw,+avx512vl,+avx2,+fma,+f16c}"
flags=""
[ -n "$features" ] && flags="-C target-feature=$features"
tdir="$root/target/nostd-${features//[^a-z0-9]/_}"
(cd "$root" && RUSTFLAGS="$flags" CARGO_TARGET_DIR="$tdir" \
  cargo build --release -q -p wrist-nostd-time)
exec "$tdir/release/wrist-nostd-time" "$@"
