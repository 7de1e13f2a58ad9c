# Sourced by the scripts that configure a build (setup.sh, tests/fuzz/run.sh): `launcher` holds
# the CMake options that compile through ccache when it is installed. Paths are taken relative to
# the checkout, so another clone (CI's) reuses the cache, and the cache has room for the three
# builds of one checkout (plain, ASan+UBSan, fuzzing: about 5.5 GB of objects before
# compression) and the versions of them before the last change, so a build after a change
# recompiles only what the change touched.
launcher=()
if command -v ccache >/dev/null; then
  launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache -DCMAKE_C_COMPILER_LAUNCHER=ccache)
  export CCACHE_BASEDIR="$PWD" CCACHE_NOHASHDIR=1 CCACHE_MAXSIZE="${CCACHE_MAXSIZE:-20G}"
fi
