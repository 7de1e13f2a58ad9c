#!/usr/bin/env bash
# Runs the bundled light-machining cell as a service and drives it over its control API with
# cellctl: start, watch every step until Complete, then stop the service and show its summary.
# The cell by default is cells/light-machining-real.json, the real stack: Robot A and Robot B
# modular_robot devices (the serial7 arm; the 3-RRRS parallel robot milling the dome), the stage
# a linear_stage, every drive a simulated CiA 402 drive on a virtual: CAN bus. Virtual time by
# default (seconds of wall time):
#   scripts/demo.sh --cell light-machining   the all-timers cell (sim_device timers, for what-if
#                                       runs), or any cells/NAME.json
#   scripts/demo.sh --real-time        the same run live, at the devices' real speed
#   scripts/demo.sh --workpieces N     another batch size (default 4)
#   scripts/demo.sh --dashboard [PORT]  live, with the web dashboard on 127.0.0.1:PORT (8080),
#                                       served on until Ctrl-C
#   scripts/demo.sh --line             a line of two cells, two cellvisord processes: the cell
#                                       hands each finished workpiece over DDS to the inspection
#                                       cell (cells/line/inspection.json), which inspects it
set -euo pipefail
cd "$(dirname "$0")/.."
time_mode=--virtual-time
cell=light-machining-real
workpieces=4
http_args=()
http_port=
line=
while [ $# -gt 0 ]; do
  case "$1" in
    --real-time) time_mode=; shift ;;
    --workpieces) workpieces=$2; shift 2 ;;
    --cell) cell=${2%.json}; cell=${cell#cells/}; shift 2 ;;
    --line) line=1; shift ;;
    --dashboard)
      time_mode=
      http_port=8080
      if [[ "${2:-}" =~ ^[0-9]+$ ]]; then http_port=$2; shift; fi
      http_args=(--http "127.0.0.1:$http_port")
      shift ;;
    *) echo "demo.sh: unknown option $1 (use --real-time, --workpieces N, --cell NAME, --dashboard [PORT], --line)" >&2; exit 2 ;;
  esac
done
[ -f "cells/$cell.json" ] || { echo "demo.sh: no cell cells/$cell.json" >&2; exit 2; }
scripts/setup.sh >&2
build=${CELLVISOR_BUILD_DIR:-build}
cellctl=$build/bin/cellctl

run=$(mktemp -d)
service=
watcher=
inspection=
cleanup() {
  [ -n "$watcher" ] && kill "$watcher" 2>/dev/null || true
  [ -n "$service" ] && kill "$service" 2>/dev/null || true
  [ -n "$inspection" ] && kill "$inspection" 2>/dev/null || true
  rm -rf "$run"
}
trap cleanup EXIT

# A one-time operator token; the service keeps only its hash.
token=$(head -c 18 /dev/urandom | base64)
"$cellctl" hash-token --role operator <<<"$token" >"$run/tokens"

# A line: the inspection cell first, in a DDS partition of this demo's own; it runs by itself
# to the end of its batch. The cell then hands its finished workpieces over to it.
line_args=()
kinds=state,step,device.fault,estop
if [ -n "$line" ]; then
  # The place of the cell's final marking: where its finished workpieces are.
  final=$(tr -d '\n' <"cells/$cell.json" | grep -o '"final": *\[ *{ *"[^"]*"' | sed 's/.*"\([^"]*\)"$/\1/')
  [ -n "$final" ] || { echo "demo.sh: cells/$cell.json has no final marking to hand over from" >&2; exit 2; }
  partition="demo_$$"
  "$build/bin/cellvisord" cells/line/inspection.json $time_mode --param "workpieces=$workpieces" \
    --set "/dds={\"partition\": \"$partition\"}" --no-api --autostart --exit-when-complete \
    --progress --log-level warn >"$run/inspection.out" 2>"$run/inspection.err" &
  inspection=$!
  line_args=(--set "/dds={\"partition\": \"$partition\"}"
             --set "/handovers=[{\"place\": \"$final\", \"to\": \"line/inspection/in\"}]")
  kinds=$kinds,handover
fi

# The service, on a free loopback port that it announces on stderr.
"$build/bin/cellvisord" "cells/$cell.json" $time_mode --param "workpieces=$workpieces" \
  "${line_args[@]}" --listen 127.0.0.1:0 "${http_args[@]}" --tokens "$run/tokens" --journal "$run/journal.db" --progress \
  --log-level warn >"$run/service.out" 2>"$run/service.err" &
service=$!
port=
for _ in $(seq 1000); do
  port=$(sed -n 's/^cellvisord: api listening on 127\.0\.0\.1:\([0-9]*\).*/\1/p' "$run/service.err" | head -1)
  [ -n "$port" ] && break
  kill -0 "$service" 2>/dev/null || { cat "$run/service.err" >&2; exit 1; }
  sleep 0.01
done
[ -n "$port" ] || { echo "demo.sh: cellvisord did not start" >&2; cat "$run/service.err" >&2; exit 1; }
export CELLVISOR_HOST=127.0.0.1:$port CELLVISOR_TOKEN=$token

clock=real
[ -n "$time_mode" ] && clock=virtual
description=$(sed -n 's/^ *"description": "\(.*\)",\{0,1\}$/\1/p' "cells/$cell.json" | head -1)
echo "cellvisor demo: cells/$cell.json, $workpieces workpieces, $clock time"
[ -n "$description" ] && echo "$description" | fold -s -w 100
[ -n "$line" ] && echo "line: its workpieces in \"$final\" go to cells/line/inspection.json (handover line/inspection/in)"
if [ -n "$http_port" ]; then
  echo "dashboard: http://127.0.0.1:$http_port/  (operator token: $token)"
fi
echo "      time  event    transition        device.instruction  workpiece"
# Subscribe first, then start: in virtual time the whole run takes milliseconds.
"$cellctl" watch --kinds "$kinds" --until Complete 2>"$run/watch.err" &
watcher=$!
for _ in $(seq 1000); do grep -q "watching" "$run/watch.err" && break; sleep 0.01; done
"$cellctl" start >/dev/null
status=0
wait "$watcher" || status=$?
watcher=

# Everything above is in the journal too: the run's last state changes, read back from it.
echo
echo "journal: the last state changes recorded"
recorded=$("$cellctl" journal --kind state --newest --limit 2 2>/dev/null) || status=$?
printf '%s\n' "$recorded" | tac  # oldest first, as above

if [ -n "$http_port" ] && [ "$status" -eq 0 ]; then
  echo "the dashboard stays at http://127.0.0.1:$http_port/; Ctrl-C stops the service"
  trap 'kill -TERM "$service" 2>/dev/null || true' INT
  wait "$service" || true
fi
# Stop the service cleanly: SIGTERM, and it prints its summary as it exits.
kill -TERM "$service" 2>/dev/null || true
wait "$service" || status=$?
service=
sed -n '/^Summary/,$p' "$run/service.out" | { echo; cat; }
if [ -n "$inspection" ]; then
  # The inspection cell ends its batch by itself once every workpiece is inspected.
  wait "$inspection" || status=$?
  inspection=
  echo
  echo "the line's second cell, cells/line/inspection.json:"
  sed -n '/^Summary/,$p' "$run/inspection.out"
  [ "$status" -eq 0 ] || cat "$run/inspection.err" >&2
fi
if [ "$status" -ne 0 ]; then
  cat "$run/watch.err" "$run/service.err" >&2
  exit "$status"
fi
