#!/usr/bin/env bash
# The CANopen real-time figures on the kernel's SocketCAN: canopen_hub_bench --bus socketcan:vcan0
# inside the QEMU guest of tests/vm (run-in-vm.sh), the drives in a cellvisor-drive-sim process
# in the guest, idle and beside a spinning process there. Prints the bench's table; figures are
# never asserted. Exit status 0 with a message when the VM cannot be had here.
#
#   tests/bench/canopen/vm_bench.sh [BUILD_DIR] [-- BENCH_ARGS...]
set -euo pipefail
src=$(cd "$(dirname "${BASH_SOURCE[0]}")/../../.." && pwd)
build=${CELLVISOR_BUILD_DIR:-$src/build}
if [ $# -gt 0 ] && [ "$1" != "--" ]; then build=$1; shift; fi
if [ "${1:-}" = "--" ]; then shift; fi
bench=$build/bin/canopen_hub_bench
sim=$build/bin/cellvisor-drive-sim
for f in "$bench" "$sim"; do
  [ -x "$f" ] || { echo "vm_bench: $f is not built (cmake --build $build --target canopen_hub_bench)" >&2; exit 1; }
done
# Two runs of 5 s each, set-up and SDO rates in an emulated guest: allow plenty.
timeout=${CELLVISOR_VM_TIMEOUT:-400}
set +e
CELLVISOR_VM_TIMEOUT=$timeout "$src/tests/vm/run-in-vm.sh" --strip --timeout "$timeout" --copy "$sim" \
  "$bench" --bus socketcan:vcan0 "$@"
rc=$?
set -e
case $rc in
  0) echo "(host load average during the run: $(cut -d' ' -f1-3 /proc/loadavg))" ;;
  77) echo "vm_bench: SKIP: the QEMU guest with SocketCAN cannot be had here (run-in-vm says why)"; rc=0 ;;
  *) echo "vm_bench: the run in the guest failed (exit status $rc)" >&2 ;;
esac
exit $rc
