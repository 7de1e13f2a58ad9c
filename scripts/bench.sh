#!/usr/bin/env bash
# Builds cellvisor with its tests and runs every benchmark in tests/bench, printing their
# figures (never asserting them). They mean something only on an otherwise idle machine; the
# load average is printed with them.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh --tests
build=${CELLVISOR_BUILD_DIR:-build}
echo "# load average $(cut -d' ' -f1-3 /proc/loadavg), $(nproc) cores"
for b in "$build"/bin/bench_* "$build"/bin/canopen_bench "$build"/bin/canopen_hub_bench; do
  [ "$(basename "$b")" = bench_api_load ] && continue  # the load client of the API scripts below
  echo "== $(basename "$b")"
  "$b"
done
# The same CSP and SDO figures on the kernel's SocketCAN (vcan0) in the QEMU guest of tests/vm;
# it says SKIP and goes on when the VM cannot be had here.
echo "== canopen_hub_bench --bus socketcan:vcan0 (in the VM)"
tests/bench/canopen/vm_bench.sh "$build"
echo "== tests/bench/api/compare_redis.sh"
tests/bench/api/compare_redis.sh "$build"
echo "== tests/bench/api/cost_per_request.sh"
tests/bench/api/cost_per_request.sh "$build"
