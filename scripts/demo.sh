#!/usr/bin/env bash
# Runs the bundled light-machining cell on simulated devices to Complete and shows each step
# as it happens, then a summary. Virtual time by default (seconds of wall time);
#   scripts/demo.sh --real-time        the same run live, at the devices' real speed
#   scripts/demo.sh --workpieces N     another batch size (default 4)
set -euo pipefail
cd "$(dirname "$0")/.."
time_mode=--virtual-time
workpieces=4
while [ $# -gt 0 ]; do
  case "$1" in
    --real-time) time_mode=; shift ;;
    --workpieces) workpieces=$2; shift 2 ;;
    *) echo "demo.sh: unknown option $1 (use --real-time, --workpieces N)" >&2; exit 2 ;;
  esac
done
scripts/setup.sh >&2
build=${CELLVISOR_BUILD_DIR:-build}
echo "cellvisor demo: the light-machining cell, $workpieces workpieces, ${time_mode:+virtual}${time_mode:-real} time"
echo "      time  event    transition        device.instruction  workpiece"
exec "$build/bin/cellvisord" cells/light-machining.json $time_mode --param "workpieces=$workpieces" \
  --autostart --exit-when-complete --progress --log-level warn
