#!/usr/bin/env bash
# hello_plugin_test.sh BUILD_DIR EXAMPLE_DIR WORK_DIR
set -euo pipefail
build=$1 example=$2 work=$3
rm -rf "$work"
mkdir -p "$work"
prefix=$work/prefix

cmake --install "$build" --prefix "$prefix" >"$work/install.log"
test -x "$prefix/bin/cellvisord"
test -f "$prefix/include/cellvisor/device.hpp"

launcher=()
command -v ccache >/dev/null && launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache)
cmake -S "$example" -B "$work/hello" -DCMAKE_PREFIX_PATH="$prefix" -DCMAKE_BUILD_TYPE=Release "${launcher[@]}" \
  >"$work/configure.log"
cmake --build "$work/hello" >"$work/build.log"
test -f "$work/hello/cellvisor_hello.so"

# Without --plugin-path the installed cellvisord must not know the greeter.
if "$prefix/bin/cellvisord" --check "$example/hello_cell.json" 2>"$work/refused.err"; then
  echo "FAIL: cellvisord accepted a cell whose plugin it was not given" >&2
  exit 1
fi
grep -q 'no plugin provides device type "greeter"' "$work/refused.err"

"$prefix/bin/cellvisord" --plugin-path "$work/hello" "$example/hello_cell.json" --listen 127.0.0.1:0 --virtual-time --autostart \
  --exit-when-complete --progress --log-level warn >"$work/run.out"
grep -q "workpieces done     2" "$work/run.out"
grep -q "done     greet" "$work/run.out"
echo "out-of-tree plugin: built against $prefix and ran to Complete"
