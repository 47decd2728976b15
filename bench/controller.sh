#!/usr/bin/env bash
# Controller speed, Rust vs NumPy in the same run:
#  1. criterion: one NeuralAdaptive::step (32 + 729 RBF nodes, both weight updates); target < 2 us
#  2. tests/python/numpy_step.py: the same step in NumPy (checked equal to the Rust step first)
#  3. the ratio (target >= 20x)
#  4. a 30 s closed-loop offline run of the paper's scenario at 1 kHz (target < 0.2 s)
# Usage: bash bench/controller.sh      (uses .venv/bin/python if present, else python3 + numpy)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${WIPCAR_PYTHON:-}
[ -n "$PY" ] || { [ -x .venv/bin/python ] && PY=.venv/bin/python || PY=python3; }
TARGET=${CARGO_TARGET_DIR:-$PWD/target}
echo "load average: $(cut -d' ' -f1-3 /proc/loadavg) on $(nproc) cores"

echo "== NumPy cross-check (same numbers as the Rust step)"
cargo run -q --release -p wipcar-controller --example step_trace -- 2000 > "$TARGET/step_trace.csv"
"$PY" tests/python/numpy_step.py --check "$TARGET/step_trace.csv"

echo "== criterion: NeuralAdaptive::step"
cargo bench -q -p wipcar-controller --bench step -- neural_adaptive_step \
  --warm-up-time 2 --measurement-time 5 2>&1 | grep -E "time:" || true
rust_ns=$("$PY" -c "import json,sys; print(json.load(open(sys.argv[1]))['median']['point_estimate'])" \
  "$TARGET/criterion/neural_adaptive_step/new/estimates.json")

echo "== NumPy step"
numpy_line=$("$PY" tests/python/numpy_step.py --bench 5000)
numpy_us=${numpy_line##* }

echo "== closed loop: 30 s paper scenario at 1 kHz"
cargo build -q --release -p wipcar-sim-ecu --bin wipcar-study
"$TARGET/release/wipcar-study" time --rate 1000 --repeat 5

"$PY" - "$rust_ns" "$numpy_us" <<'PYEOF'
import sys
rust_us = float(sys.argv[1]) / 1000.0
numpy_us = float(sys.argv[2])
print(f"NeuralAdaptive::step  rust median {rust_us:.3f} us (target < 2 us)")
print(f"NeuralAdaptive::step  numpy median {numpy_us:.2f} us")
print(f"ratio numpy / rust    {numpy_us / rust_us:.1f}x (target >= 20x)")
PYEOF
