#!/usr/bin/env bash
# The whole wipcar test suite, from a fresh Debian 12 machine: installs what it needs
# (Debian packages, a Python virtualenv with the pinned tools of tests/python/requirements.txt),
# then runs the Rust checks (fmt, clippy, doc, every test), then each stage in tests/ci.d/ in order.
# Usage: bash tests/run-all.sh        (as root, or with sudo available for apt-get)
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
export CARGO_TERM_COLOR=${CARGO_TERM_COLOR:-never}
start=$(date +%s)
stamp() { echo "== [$(( $(date +%s) - start ))s] $*"; }

# --- set-up -----------------------------------------------------------------------------------
APT_PACKAGES="python3-venv can-utils qemu-system-x86 busybox-static cpio iproute2 patch"
missing=""
for p in $APT_PACKAGES; do dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"; done
if [ -n "$missing" ]; then
  stamp "installing Debian packages:$missing"
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO=sudo
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq $missing >/dev/null
fi
if [ ! -x .venv/bin/python ] || ! cmp -s tests/python/requirements.txt .venv/.requirements; then
  stamp "creating .venv with tests/python/requirements.txt"
  python3 -m venv .venv
  .venv/bin/pip install -q --disable-pip-version-check -r tests/python/requirements.txt
  cp tests/python/requirements.txt .venv/.requirements
fi
export WIPCAR_PYTHON="$ROOT/.venv/bin/python"
export PATH="$ROOT/.venv/bin:$PATH"
command -v cargo-nextest >/dev/null || cargo install --locked cargo-nextest
. tests/ci-profile.sh

# --- Rust checks ------------------------------------------------------------------------------
stamp "cargo fmt --check"
cargo fmt --all -- --check
stamp "cargo clippy"
cargo clippy --workspace --all-targets --locked -- -D warnings
stamp "cargo doc"
RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --locked
stamp "cargo nextest (unit, property and end-to-end tests; profile $CI_PROFILE)"
cargo nextest run --workspace --locked --no-fail-fast --cargo-profile "$CI_PROFILE"
stamp "doc tests"
cargo test --workspace --doc --locked --profile "$CI_PROFILE"

# --- stages: cross-checks against other tools, benches in check mode, the vcan VM ---------------
for stage in tests/ci.d/*.sh; do
  [ -e "$stage" ] || continue
  stamp "stage $stage"
  bash "$stage"
done
stamp "all tests passed"
