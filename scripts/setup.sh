#!/usr/bin/env bash
# Installs what cellvisor needs from Debian's archive (only what is missing), then configures
# and builds into build/ (or $CELLVISOR_BUILD_DIR). Safe to run again: it skips what is done.
#   scripts/setup.sh [--tests] [--build-dir DIR] [--sanitize] [--no-build] [-- extra cmake args]
# Without --tests it installs and builds the product only: cellvisord, cellctl, the tools, the
# plugins and the dashboard (what scripts/demo.sh runs; bundled from web/'s npm packages, which
# npm ci installs from web/package-lock.json when that changed). --tests adds what the tests need
# (the test libraries, KDL, python-can, QEMU and the VM's kernel, Redis, Chromium) and builds the
# tests and benchmarks too.
set -euo pipefail
cd "$(dirname "$0")/.."

build_dir=${CELLVISOR_BUILD_DIR:-build}
sanitize=OFF
do_build=1
tests=0
extra=()
while [ $# -gt 0 ]; do
  case "$1" in
    --build-dir) build_dir=$2; shift 2 ;;
    --sanitize) sanitize=ON; shift ;;
    --tests) tests=1; shift ;;
    --no-build) do_build=0; shift ;;
    --) shift; extra=("$@"); break ;;
    *) echo "setup.sh: unknown option $1" >&2; exit 2 ;;
  esac
done

# What the product builds with.
packages=(
  build-essential cmake ninja-build ccache pkg-config
  libboost-dev libboost-system-dev nlohmann-json3-dev libvalijson-dev libspdlog-dev libfmt-dev
  libcli11-dev libeigen3-dev libsimdjson-dev libsqlite3-dev libssl-dev libpugixml-dev libfastrtps-dev libfastcdr-dev
  fastddsgen default-jre-headless
  libopenmpi-dev openmpi-bin
)
# Node.js and npm bundle the dashboard (Vite, three.js, dagre; web/package-lock.json).
command -v node >/dev/null && command -v npm >/dev/null || packages+=(nodejs npm)
# What the tests use: Google Test and Benchmark, KDL as an independent reference, python-can as
# an independent CAN peer, QEMU for the real-SocketCAN test in a VM, Redis as the API's anchor
# (and valgrind to count what a request costs it), fastdds-tools to clean Fast DDS shared memory,
# Chromium and Firefox ESR for the dashboard's browser tests (on Node.js with npm packages; Xvfb
# gives Firefox the X display its WebGL probe needs), clang and its libFuzzer runtime for
# tests/fuzz/run.sh.
if [ "$tests" = 1 ]; then
  packages+=(libgtest-dev libgmock-dev libbenchmark-dev
    liborocos-kdl-dev python3-can socat qemu-system-x86 busybox-static cpio file xz-utils
    openssl redis-server redis-tools valgrind chromium firefox-esr xvfb clang libclang-rt-dev fastdds-tools)
fi

if [ "$(id -u)" -ne 0 ]; then sudo=sudo; else sudo=; fi
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing ${missing[*]}"
  $sudo apt-get update -q
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -q --no-install-recommends "${missing[@]}"
fi

# The kernel for the real-SocketCAN test in a VM (apt-get download; nothing is installed).
if [ "$tests" = 1 ] && [ -x tests/vm/setup-kernel.sh ]; then
  tests/vm/setup-kernel.sh || { $sudo apt-get update -q && tests/vm/setup-kernel.sh; } ||
    echo "setup: the VM test's kernel could not be fetched; that test will be skipped" >&2
fi

# The dashboard's npm packages (web/package-lock.json: Vite, three.js, dagre, and playwright-core
# and puppeteer-core for its browser tests), only when the lock file changed. Without them the
# build still succeeds and says that the dashboard was not built.
if [ -f web/package-lock.json ] && command -v npm >/dev/null; then
  if ! cmp -s web/package-lock.json web/node_modules/.cellvisor-installed-lock 2>/dev/null; then
    if (cd web && npm ci --no-audit --no-fund --loglevel=error); then
      cp web/package-lock.json web/node_modules/.cellvisor-installed-lock
    else
      echo "setup: npm ci in web/ failed; the dashboard will not be built and its browser tests are skipped" >&2
    fi
  fi
else
  echo "setup: npm is missing; the dashboard will not be built" >&2
fi

[ "$do_build" = 1 ] || exit 0

. scripts/ccache-env.sh
sanitize_args=()
[ "$sanitize" = ON ] && sanitize_args=(-DCELLVISOR_BUILD_BENCH=OFF)
if [ "$tests" = 1 ]; then
  # Configure again when the build directory was set up for the product only.
  if [ ! -f "$build_dir/build.ninja" ] || ! grep -q '^CELLVISOR_BUILD_TESTS:BOOL=ON' "$build_dir/CMakeCache.txt"; then
    cmake -S . -B "$build_dir" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCELLVISOR_BUILD_TESTS=ON \
      -DCELLVISOR_SANITIZE="$sanitize" "${sanitize_args[@]}" "${launcher[@]}" "${extra[@]}"
  fi
  cmake --build "$build_dir" -j"$(nproc)"
else
  # A build directory already set up with the tests keeps them; only the product is built.
  if [ ! -f "$build_dir/build.ninja" ]; then
    cmake -S . -B "$build_dir" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCELLVISOR_BUILD_TESTS=OFF \
      -DCELLVISOR_SANITIZE="$sanitize" "${sanitize_args[@]}" "${launcher[@]}" "${extra[@]}"
  fi
  cmake --build "$build_dir" -j"$(nproc)" --target cellvisor_product
fi
