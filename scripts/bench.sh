#!/usr/bin/env bash
# Builds cellvisor and runs every benchmark in tests/bench, printing their figures.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
build=${CELLVISOR_BUILD_DIR:-build}
for b in "$build"/bin/bench_* "$build"/bin/canopen_bench "$build"/bin/canopen_hub_bench; do
  echo "== $(basename "$b")"
  "$b"
done
# The same CSP and SDO figures on the kernel's SocketCAN (vcan0) in the QEMU guest of tests/vm;
# it says SKIP and goes on when the VM cannot be had here.
echo "== canopen_hub_bench --bus socketcan:vcan0 (in the VM)"
tests/bench/canopen/vm_bench.sh "$build"
