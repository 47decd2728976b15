# Sourced (from the repository's root) by tests/run-all.sh, the stages of tests/ci.d/ and
# tests/vcan-vm/run.sh: the cargo profile that CI builds everything in.
#
# One profile for all of it, `ci` (Cargo.toml: release's optimisation with debug assertions and
# overflow checks), so that the tests, the stages' tools and check-mode benches and the vcan
# VM's binaries come from a single build of the workspace: on 2 cores a second full build (the
# dev profile for the tests, then release for the stages) cost about 8 of the suite's 52 minutes.
# WIPCAR_CI_PROFILE=dev (or release) runs the same on another profile.
CI_PROFILE=${WIPCAR_CI_PROFILE:-ci}
case "$CI_PROFILE" in
  dev | test) CI_PROFILE_DIR=debug ;;
  bench) CI_PROFILE_DIR=release ;;
  *) CI_PROFILE_DIR=$CI_PROFILE ;;
esac
# Where that profile's binaries are, for every stage (relative to the repository's root unless
# CARGO_TARGET_DIR is absolute; the repository sets no other target dir).
CI_BIN_DIR="${CARGO_TARGET_DIR:-target}/$CI_PROFILE_DIR"
