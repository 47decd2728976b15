#!/usr/bin/env bash
# Stage 15: the layout's one-way dependencies.
#  - `wipcar-gateway --no-default-features` (the service alone, the vehicle build) builds
#    optimised (the ci profile: release's optimisation) and its clippy is clean, and its normal dependency tree holds neither the simulator
#    (wipcar-sim-ecu) nor plotters: only the lab (feature `lab`) reaches them.
#  - the simulator's normal dependency tree holds no wipcar-controller (it knows dbc and
#    drivers only).
#  - no source file of ours (src/, outside test modules in files of their own) is over 700
#    lines; functions over 100 lines are refused by clippy's too_many_lines (clippy.toml).
#  - vendor/ is third-party code, not ours, and not held to those rules. Splitting its files
#    would turn a small upstreamable patch into a fork. What is checked instead: each vendored
#    crate is the published one plus exactly the patch its PATCH.md describes
#    (tests/vendor-check.sh).
set -euo pipefail
cd "$(dirname "$0")/../.."
. tests/ci-profile.sh
cargo build --locked -q --profile "$CI_PROFILE" -p wipcar-gateway --no-default-features
cargo clippy --locked -q -p wipcar-gateway --no-default-features --all-targets -- -D warnings
tree=$(cargo tree --locked -p wipcar-gateway --no-default-features -e normal --prefix none)
if bad=$(grep -E '^(wipcar-sim-ecu|plotters) ' <<<"$tree"); then
  echo "15-layout: the gateway's service depends on the lab's crates:" >&2
  echo "$bad" | sort -u >&2
  exit 1
fi
sim=$(cargo tree --locked -p wipcar-sim-ecu -e normal --prefix none)
if grep -qE '^wipcar-controller ' <<<"$sim"; then
  echo "15-layout: wipcar-sim-ecu depends on wipcar-controller" >&2
  exit 1
fi
long=$(find dbc drivers controller sim-ecu gateway tests/src -path '*/src/*' -name '*.rs' \
  ! -name tests.rs ! -path '*/tests/*' -exec wc -l {} + | awk '$2 != "total" && $1 > 700')
if [ -n "$long" ]; then
  echo "15-layout: source files over 700 lines:" >&2
  echo "$long" >&2
  exit 1
fi
bash tests/vendor-check.sh
echo "15-layout: the service builds without the lab; no wipcar-sim-ecu or plotters in its tree, no wipcar-controller in the simulator's; no source file of ours over 700 lines; vendor/ as published plus its patches"
