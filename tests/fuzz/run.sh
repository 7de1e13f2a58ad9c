#!/usr/bin/env bash
# Builds every libFuzzer target of the tree with clang (ASan + UBSan, coverage in every
# library, in a build directory of its own) and runs each for SECONDS (default 60).
#   tests/fuzz/run.sh [SECONDS] [TARGET...]      e.g. tests/fuzz/run.sh 20 api_fuzz_request
# A target NAME_fuzz_WHAT starts from its seed corpus, tests/fuzz/corpus/NAME_WHAT,
# tests/fuzz/NAME/corpus/WHAT or tests/fuzz/corpus/WHAT; what it finds goes to
# BUILD/fuzz-corpus/TARGET (the seed folder is never written), a crash to
# BUILD/fuzz-artifacts/TARGET-crash-... (kept: copy it into the seed corpus once fixed, so the
# corpus replay test in every build runs it). Exits non-zero if a target crashed or could not
# run. CELLVISOR_FUZZ_BUILD_DIR overrides the build folder (build-fuzz); CELLVISOR_FUZZ_JOBS the
# build's parallel jobs (all cores); CELLVISOR_FUZZ_SEED fixes libFuzzer's seed (random without),
# so a run that found something can be repeated.
set -euo pipefail
cd "$(dirname "$0")/../.."

seconds=${1:-60}
[ $# -gt 0 ] && shift
case "$seconds" in '' | *[!0-9]*) echo "run.sh: SECONDS must be a whole number, not '$seconds'" >&2; exit 64 ;; esac
build_dir=${CELLVISOR_FUZZ_BUILD_DIR:-build-fuzz}

if ! command -v clang++ >/dev/null; then
  echo "run.sh: clang++ is missing; scripts/setup.sh installs it (Debian: clang, libclang-rt-dev)" >&2
  exit 2
fi

. scripts/ccache-env.sh
# Configured each time, also over an existing folder: targets added to the tree since are then
# known, and a folder configured otherwise gets the options a fuzzing build needs.
# Every library gets coverage instrumentation (fuzzer-no-link), so the fuzzer sees into
# the code under test and not only into the target's own file. clang's warnings are not
# gcc's: they do not stop this build.
cmake -S . -B "$build_dir" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_C_COMPILER="$(command -v clang)" -DCMAKE_CXX_COMPILER="$(command -v clang++)" \
  -DCMAKE_C_FLAGS=-fsanitize=fuzzer-no-link -DCMAKE_CXX_FLAGS=-fsanitize=fuzzer-no-link \
  -DCELLVISOR_FUZZ=ON -DCELLVISOR_SANITIZE=ON -DCELLVISOR_WERROR=OFF -DCELLVISOR_BUILD_BENCH=OFF \
  "${launcher[@]}"

if [ $# -gt 0 ]; then
  targets=("$@")
else
  mapfile -t targets < <(ninja -C "$build_dir" -t targets all | sed -n 's/^\([a-z0-9]*_fuzz_[a-z0-9_]*\): phony$/\1/p' |
    grep -v -e '_corpus$' -e '_replay$' | sort -u)
fi
if [ ${#targets[@]} -eq 0 ]; then
  echo "run.sh: no fuzz targets in $build_dir" >&2
  exit 2
fi
cmake --build "$build_dir" -j"${CELLVISOR_FUZZ_JOBS:-$(nproc)}" --target "${targets[@]}"

export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
mkdir -p "$build_dir/fuzz-artifacts"
failed=()
for t in "${targets[@]}"; do
  room=${t%%_fuzz_*}
  what=${t#*_fuzz_}
  seeds=tests/fuzz/corpus/${room}_${what}
  [ -d "$seeds" ] || seeds=tests/fuzz/$room/corpus/$what
  [ -d "$seeds" ] || seeds=tests/fuzz/corpus/$what
  if [ ! -d "$seeds" ]; then
    echo "run.sh: $t: no seed corpus (tests/fuzz/corpus/${room}_${what})" >&2
    failed+=("$t")
    continue
  fi
  work=$build_dir/fuzz-corpus/$t
  mkdir -p "$work"
  echo "== $t, $seconds s, seeds from $seeds"
  if [ ! -x "$build_dir/bin/$t" ]; then
    echo "run.sh: $t: not built ($build_dir/bin/$t)" >&2
    failed+=("$t")
    continue
  fi
  seed=()
  [ -n "${CELLVISOR_FUZZ_SEED:-}" ] && seed=(-seed="$CELLVISOR_FUZZ_SEED")
  if ! "$build_dir/bin/$t" "${seed[@]}" -max_total_time="$seconds" -print_final_stats=1 -timeout=30 -rss_limit_mb=2560 \
    -artifact_prefix="$build_dir/fuzz-artifacts/$t-" "$work" "$seeds"; then
    failed+=("$t")
  fi
done

if [ ${#failed[@]} -gt 0 ]; then
  echo "run.sh: failed: ${failed[*]} (inputs in $build_dir/fuzz-artifacts/)" >&2
  exit 1
fi
echo "run.sh: ${#targets[@]} targets ran $seconds s each without a finding"
