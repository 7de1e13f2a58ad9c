#!/usr/bin/env bash
# Builds cellvisor with its tests and runs every benchmark in tests/bench, printing their
# figures (never asserting them). They mean something only on an otherwise idle machine; the
# load average is printed with them.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh --tests
build=${CELLVISOR_BUILD_DIR:-build}
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
load_at_start=$(cut -d' ' -f1-3 /proc/loadavg)
echo "# load average $load_at_start, $(nproc) cores"
for b in "$build"/bin/bench_* "$build"/bin/canopen_bench "$build"/bin/canopen_hub_bench; do
  [ "$(basename "$b")" = bench_api_load ] && continue  # the load client of the API scripts below
  echo "== $(basename "$b")"
  "$b" | tee "$out/$(basename "$b")"
done
# The same CSP and SDO figures on the kernel's SocketCAN (vcan0) in the QEMU guest of tests/vm;
# it says SKIP and goes on when the VM cannot be had here.
echo "== canopen_hub_bench --bus socketcan:vcan0 (in the VM)"
tests/bench/canopen/vm_bench.sh "$build"
echo "== tests/bench/api/compare_redis.sh"
tests/bench/api/compare_redis.sh "$build" | tee "$out/compare_redis"
echo "== tests/bench/api/cost_per_request.sh"
tests/bench/api/cost_per_request.sh "$build"

# The figures of the performance goals again, each beside its anchor, from the runs above.
field() { sed -n "s/.* $1=\([0-9.]*\).*/\1/p" | head -1; }
api=$(grep "target=cellvisord-cell.state connections=50 depth=1 " "$out/compare_redis" | head -1)
red=$(grep "target=redis-ping connections=50 depth=1 " "$out/compare_redis" | head -1)
echo
echo "== summary (load average at the start $load_at_start, now $(cut -d' ' -f1-3 /proc/loadavg))"
printf '%-46s %16s %16s %8s\n' "figure" "cellvisor" "anchor" "ratio"
if [ -n "$api" ] && [ -n "$red" ]; then
  a=$(echo "$api" | field rps) r=$(echo "$red" | field rps)
  printf '%-46s %16s %16s %8s\n' "cell.state req/s vs Redis PING, 50 conn" "$a" "$r" \
    "$(awk -v a="$a" -v b="$r" 'BEGIN {printf "%.2f", a / b}')"
  printf '%-46s %16s %16s\n' "  p99 latency (us)" "$(echo "$api" | field p99_us)" "$(echo "$red" | field p99_us)"
fi
awk '/^100 cycles of 100/ {printf "%-46s %16s %16s %8s\n", "engine M firings/s vs worklist, 100 cycles", $(NF-2), $(NF-1), $NF}' \
  "$out/bench_petri_fire"
awk '$1 ~ /^(serial7|arm6)$/ && $3 ~ /^(fk|jacobian|rnea)$/ {
       printf "%-46s %16s %16s %8s\n", "kinematics " $1 " " $3 " ns vs KDL", $4, $5, $6 }' \
  "$out/bench_kinematics"
awk '$1 == "full" { for (i = 2; i <= NF; i++) { split($i, kv, "="); v[kv[1]] = kv[2] }
       printf "%-46s %16s %16s %8.2f\n", "analysis s, all phases vs state graph", v["total_s"], v["graph_s"], v["total_s"] / v["graph_s"] }' \
  "$out/bench_petri_analysis"
