#!/usr/bin/env bash
# Controller cross-check: the NumPy implementation of NeuralAdaptive::step
# (tests/python/numpy_step.py, run with the venv's numpy) must produce the same torques and weight
# norms as the Rust step over 3000 steps (relative difference <= 1e-9), so that the speed
# comparison in bench/controller.sh compares the same computation.
set -euo pipefail
cd "$(dirname "$0")/../.."
. tests/ci-profile.sh
PY=${WIPCAR_PYTHON:?WIPCAR_PYTHON must point at the venv python (tests/run-all.sh sets it)}
"$PY" -c "import numpy" || { echo "numpy missing in $PY" >&2; exit 1; }
out=$(mktemp)
trap 'rm -f "$out"' EXIT
cargo run -q --locked --profile "$CI_PROFILE" -p wipcar-controller --example step_trace -- 3000 > "$out"
"$PY" tests/python/numpy_step.py --check "$out"
