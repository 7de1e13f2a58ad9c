#!/usr/bin/env bash
# The control API beside Redis on the same machine in the same run: bench_api_load against
# cellvisord (cell.state) and against redis-server (inline PING), and redis-benchmark -t ping,
# then the ratios. Figures are printed, never asserted.
#   tests/bench/api/compare_redis.sh [BUILD_DIR] [--connections N] [--seconds S]
# Needs the Debian packages redis-server and redis-tools.
set -euo pipefail
cd "$(dirname "$0")/../../.."
build=${1:-${CELLVISOR_BUILD_DIR:-build}}
[ $# -gt 0 ] && shift
connections=50
seconds=3
while [ $# -gt 0 ]; do
  case "$1" in
    --connections) connections=$2; shift 2 ;;
    --seconds) seconds=$2; shift 2 ;;
    *) echo "compare_redis.sh: unknown option $1" >&2; exit 64 ;;
  esac
done
for tool in redis-server redis-benchmark; do
  command -v $tool >/dev/null || { echo "compare_redis.sh: $tool missing (apt-get install redis-server redis-tools)" >&2; exit 2; }
done
run=$(mktemp -d)
pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; wait 2>/dev/null || true; rm -rf "$run"; }
trap cleanup EXIT

free_port() { /usr/bin/python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }

"$build/bin/cellvisord" cells/light-machining.json --listen 127.0.0.1:0 --allow-anonymous-observer \
  --max-connections-per-address 0 --log-level warn 2>"$run/cellvisord.err" >/dev/null &
pids+=($!)
for _ in $(seq 500); do grep -q "api listening" "$run/cellvisord.err" && break; sleep 0.01; done
api_port=$(sed -n 's/.*api listening on 127\.0\.0\.1:\([0-9]*\).*/\1/p' "$run/cellvisord.err" | head -1)
[ -n "$api_port" ] || { cat "$run/cellvisord.err" >&2; exit 3; }

redis_port=$(free_port)
redis-server --port "$redis_port" --bind 127.0.0.1 --save '' --appendonly no --daemonize no >"$run/redis.log" 2>&1 &
pids+=($!)
for _ in $(seq 500); do redis-cli -p "$redis_port" ping >/dev/null 2>&1 && break; sleep 0.01; done

echo "# $(nproc) cores, $connections connections, ${seconds} s per run, loopback"
field() { sed -n "s/.* $1=\([0-9.]*\).*/\1/p"; }
for depth in 1 16; do
  api=$("$build/bin/bench_api_load" --port "$api_port" --connections "$connections" --depth "$depth" --seconds "$seconds")
  echo "$api"
  red=$("$build/bin/bench_api_load" --port "$redis_port" --redis --connections "$connections" --depth "$depth" --seconds "$seconds")
  echo "$red"
  echo "ratio depth=$depth cellvisord/redis-ping (same client): $(echo "$api $red" | awk '{for(i=1;i<=NF;i++) if($i ~ /^rps=/){split($i,a,"="); r[n++]=a[2]}} END {printf "%.2f", r[0]/r[1]}')"
done
rb=$(redis-benchmark -p "$redis_port" -t ping -c "$connections" -n 200000 -q 2>/dev/null | tr '\r' '\n' |
  grep -E "^PING_(INLINE|MBULK): [0-9.]+ requests per second")
echo "redis-benchmark -t ping -c $connections:"
echo "$rb" | sed 's/^/  /'
rb_rps=$(echo "$rb" | sed -n 's/^PING_INLINE: \([0-9.]*\) requests per second.*/\1/p' | head -1)
api1=$("$build/bin/bench_api_load" --port "$api_port" --connections "$connections" --depth 1 --seconds "$seconds")
echo "$api1"
api_rps=$(echo "$api1" | field rps)
api_p99=$(echo "$api1" | field p99_us)
if [ -n "$rb_rps" ]; then
  echo "ratio cellvisord cell.state / redis-benchmark PING_INLINE at $connections connections: $(awk -v a="$api_rps" -v b="$rb_rps" 'BEGIN{printf "%.2f", a/b}') (goal >= 0.50); p99 ${api_p99} us (goal < 1000)"
fi
