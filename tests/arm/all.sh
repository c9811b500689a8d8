#!/usr/bin/env bash
# Every ARM check, from nothing: the cross environment, then the aarch64 runtime tests (kernels
# on the portable and NEON paths against the f64 reference), the small golden cases against
# LeRobot (NEON path), bit-equality of the portable path with x86_64's record, the Cortex-M
# image under qemu-system-arm, and the instruction counts NEON / portable under
# qemu-system-aarch64. Stops at the first failure; prints each step's time at the end.
#
#   bash tests/arm/all.sh          # needs root; about 30 minutes on a new 2-core machine
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
times=()
step() {
  local name=$1
  shift
  echo "=== arm: $name"
  local t0
  t0=$(date +%s)
  "$@"
  times+=("$name: $(( $(date +%s) - t0 )) s")
}
step "setup" bash "$here/setup.sh"
step "runtime unit tests (aarch64, qemu-aarch64)" bash "$here/run.sh"
step "golden cases (aarch64, NEON path)" bash "$here/run.sh" -p wrist-tests --test golden_policy -- --nocapture
step "portable path bits equal x86_64's" bash "$here/run.sh" -p wrist-tests --test portable_bits -- --nocapture
step "Cortex-M image (qemu-system-arm mps2-an500)" bash "$here/cortex-m.sh"
step "instruction counts (qemu-system-aarch64 + plugin)" bash "$here/count.sh"
echo "=== arm: all checks passed"
printf '  %s\n' "${times[@]}"
