#!/usr/bin/env bash
# What one request costs the server in its own code, counted rather than timed, so the figure
# holds on a busy machine too: user-space instructions per request (valgrind's callgrind), for
# cellvisord answering `cell.state` and for redis-server answering an inline PING, driven by
# the same small client (tests/bench/api/sequential_client.py: C connections, N requests each,
# one in flight). Figures are printed, never asserted. System calls are not counted: a server
# slowed down by a tracer finds the next request already waiting and takes another path.
#   tests/bench/api/cost_per_request.sh [BUILD_DIR] [--requests N] [--connections C]
# Needs the Debian packages valgrind, redis-server and redis-tools.
set -euo pipefail
cd "$(dirname "$0")/../../.."
build=${1:-${CELLVISOR_BUILD_DIR:-build}}
[ $# -gt 0 ] && shift
requests=1000
connections=4
while [ $# -gt 0 ]; do
  case "$1" in
    --requests) requests=$2; shift 2 ;;
    --connections) connections=$2; shift 2 ;;
    *) echo "cost_per_request.sh: unknown option $1" >&2; exit 64 ;;
  esac
done
for tool in valgrind callgrind_control callgrind_annotate redis-server redis-cli; do
  command -v $tool >/dev/null || { echo "cost_per_request.sh: $tool missing (apt-get install valgrind redis-server redis-tools)" >&2; exit 2; }
done
client=tests/bench/api/sequential_client.py
run=$(mktemp -d)
pid=
cleanup() { [ -n "$pid" ] && kill "$pid" 2>/dev/null; wait 2>/dev/null || true; rm -rf "$run"; }
trap cleanup EXIT
free_port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }

# start WRAPPER... -- : starts the server under WRAPPER, sets pid and port.
start_cellvisord() {
  "$@" "$build/bin/cellvisord" cells/light-machining.json --listen 127.0.0.1:0 \
    --allow-anonymous-observer --log-level warn 2>"$run/server.err" >/dev/null &
  pid=$!
  for _ in $(seq 3000); do grep -q "api listening" "$run/server.err" && break; sleep 0.01; done
  port=$(sed -n 's/.*api listening on 127\.0\.0\.1:\([0-9]*\).*/\1/p' "$run/server.err" | head -1)
  [ -n "$port" ] || { cat "$run/server.err" >&2; exit 3; }
}
start_redis() {
  port=$(free_port)
  "$@" redis-server --port "$port" --bind 127.0.0.1 --save '' --appendonly no >"$run/server.err" 2>&1 &
  pid=$!
  for _ in $(seq 3000); do redis-cli -p "$port" ping >/dev/null 2>&1 && break; sleep 0.01; done
}
stop() { kill -INT "$pid" 2>/dev/null; wait "$pid" 2>/dev/null || true; pid=; }
total=$((requests * connections))

# instructions TARGET START: callgrind counts from a zeroed point to a dump after the requests.
instructions() {
  rm -f "$run"/cg.*
  $2 valgrind --tool=callgrind --callgrind-out-file="$run/cg.%p" --dump-instr=no
  python3 $client "$1" "$port" 100 "$connections"  # warm up (the server runs 20-50x slower)
  callgrind_control -z "$pid" >/dev/null 2>&1
  python3 $client "$1" "$port" "$requests" "$connections"
  callgrind_control -d "$pid" >/dev/null 2>&1
  sleep 0.5
  stop
  local ir
  ir=$(callgrind_annotate "$(ls "$run"/cg.*.1)" 2>/dev/null | awk '/PROGRAM TOTALS/ {gsub(",", "", $1); print $1}')
  awk -v a="$ir" -v r="$total" 'BEGIN {printf "%.0f", a / r}'
}
echo "# $total requests on $connections connections, one in flight each, loopback; load $(cut -d' ' -f1-3 /proc/loadavg)"
cv_ir=$(instructions cellvisor start_cellvisord)
rd_ir=$(instructions redis start_redis)
echo "cellvisord cell.state: user instructions/request=$cv_ir"
echo "redis-server PING:     user instructions/request=$rd_ir"
