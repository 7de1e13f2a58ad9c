#!/usr/bin/env bash
# Builds cellvisor (through setup.sh) and runs every test with ctest.
#   scripts/test.sh [--build-dir DIR] [--sanitize] [ctest args...]
set -euo pipefail
cd "$(dirname "$0")/.."
build_dir=${CELLVISOR_BUILD_DIR:-build}
setup_args=()
while [ $# -gt 0 ]; do
  case "$1" in
    --build-dir) build_dir=$2; shift 2 ;;
    --sanitize) setup_args+=(--sanitize); shift ;;
    *) break ;;
  esac
done
scripts/setup.sh --tests --build-dir "$build_dir" "${setup_args[@]}"
cd "$build_dir"
ctest --output-on-failure -j"$(nproc)" "$@"
