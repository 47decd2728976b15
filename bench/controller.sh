#!/usr/bin/env bash
# Controller speed, Rust vs NumPy in the same run:
#  1. criterion: one NeuralAdaptive::step (32 + 729 RBF nodes, both weight updates); target < 2 us
#  2. tests/python/numpy_step.py: the same step in NumPy (checked equal to the Rust step first)
#  3. the ratio (target >= 20x), on wall time and on CPU time (the machine is shared: wall time
#     includes waiting for a core, CPU time does not; both are printed)
#  4. a 30 s closed-loop offline run of the paper's scenario at 1 kHz (target < 0.2 s)
# Usage: bash bench/controller.sh      (uses $WIPCAR_PYTHON, else .venv/bin/python, else python3)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${WIPCAR_PYTHON:-}
if [ -z "$PY" ]; then
  if [ -x .venv/bin/python ]; then PY=.venv/bin/python; else PY=python3; fi
fi
TARGET=${CARGO_TARGET_DIR:-$PWD/target}
echo "load average: $(cut -d' ' -f1-3 /proc/loadavg) on $(nproc) cores"

echo "== NumPy cross-check (same numbers as the Rust step)"
cargo run -q --release -p wipcar-controller --example step_trace -- 2000 > "$TARGET/step_trace.csv"
"$PY" tests/python/numpy_step.py --check "$TARGET/step_trace.csv"

echo "== criterion: NeuralAdaptive::step (wall time)"
cargo bench -q -p wipcar-controller --bench step -- neural_adaptive_step \
  --warm-up-time 2 --measurement-time 5 2>&1 | grep -E "time:" || true
rust_ns=$("$PY" -c "import json,sys; print(json.load(open(sys.argv[1]))['median']['point_estimate'])" \
  "$TARGET/criterion/neural_adaptive_step/new/estimates.json")

echo "== Rust step, CPU time over 1e6 steps"
cargo build -q --release -p wipcar-controller --example step_loop
rust_cpu=$("$TARGET/release/examples/step_loop" 1000000 | awk '/rust_step_us_cpu/ {print $2}')

echo "== NumPy step (5000 steps)"
numpy_out=$("$PY" tests/python/numpy_step.py --bench 5000)
numpy_us=$(echo "$numpy_out" | awk '/numpy_step_us_median/ {print $2}')
numpy_cpu=$(echo "$numpy_out" | awk '/numpy_step_us_cpu/ {print $2}')

echo "== closed loop: 30 s paper scenario at 1 kHz (target < 0.2 s)"
cargo build -q --release -p wipcar-gateway
"$TARGET/release/wipcar-gateway" study time --rate 1000 --repeat 5

"$PY" - "$rust_ns" "$numpy_us" "$rust_cpu" "$numpy_cpu" <<'PYEOF'
import sys
rust_us = float(sys.argv[1]) / 1000.0
numpy_us, rust_cpu, numpy_cpu = map(float, sys.argv[2:5])
print(f"NeuralAdaptive::step  rust  wall median {rust_us:.3f} us (criterion), cpu {rust_cpu:.3f} us (target < 2 us)")
print(f"NeuralAdaptive::step  numpy wall median {numpy_us:.2f} us, cpu {numpy_cpu:.2f} us")
print(f"ratio numpy / rust    wall {numpy_us / rust_us:.1f}x, cpu {numpy_cpu / rust_cpu:.1f}x (target >= 20x)")
PYEOF
