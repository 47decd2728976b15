#!/usr/bin/env bash
# MAVLink speed figures, printed:
#   - the effect of telemetry on a control-loop-like timing probe (the fake-vehicle harness's
#     500 Hz thread): rounds alternate between the loop alone and the loop with the MAVLink
#     service at its default streams plus a pymavlink GCS asking ATTITUDE at 50 Hz; wake-up
#     lateness and cycle time p50/p99/max, overruns, and the issue's target (p99 within 10 %);
#   - the real loop: `wipcar-gateway demo` in real time, MAVLink at the default streams with
#     nobody listening vs with the 50 Hz-ATTITUDE GCS: the demo's latency p99 (summary.json);
#   - encode / encode+sign / parse+decode of one ATTITUDE frame, this crate vs pymavlink (the
#     competing tool), same run.
# Usage: bash bench/mavlink.sh [--quick]     (quick: 2 rounds x 4 s; default 3 rounds x 10 s)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${WIPCAR_PYTHON:-.venv/bin/python}
"$PY" -c 'import pymavlink' || { echo "bench/mavlink.sh: pymavlink missing in $PY" >&2; exit 1; }
SECS=10; ROUNDS=3
[ "${1:-}" = "--quick" ] && { SECS=4; ROUNDS=2; }
cargo build -p wipcar-gateway --example mavlink_fake_vehicle --bin wipcar-gateway --release --locked --quiet
TARGET=$(cargo metadata --format-version 1 --no-deps --locked | "$PY" -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])')
BIN="$TARGET/release/examples/mavlink_fake_vehicle"
[ -x "$BIN" ] || { echo "bench/mavlink.sh: $BIN was not built" >&2; exit 1; }
echo "machine: $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg)"
"$PY" tests/python/mavlink_bench.py "$BIN" "$SECS" "$ROUNDS" "$TARGET/release/wipcar-gateway"
