#!/usr/bin/env bash
# Stage 65: run.mcap read by an independent reader (the Python `mcap` package) and validated
# with jsonschema (tests/python/mcap_check.py): `/can/raw` has one message per can.log line,
# the same frames in order at the same times; `/controller` and `/truth` one per run.csv row;
# every message validates against its channel's JSON Schema; `/can/IMU_TILT` equals cantools'
# decoding of the frames, its schema has the DBC's units and ranges. On the paper's scenario
# and on an injected fault (a fault's messages validate too).
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=${WIPCAR_PYTHON:-.venv/bin/python}
cargo build --locked -q -p wipcar-gateway
GW=${CARGO_TARGET_DIR:-target}/debug/wipcar-gateway
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT

"$GW" demo --fast --out "$OUT/paper" --log-level error > /dev/null
"$PY" tests/python/mcap_check.py "$OUT/paper"
"$GW" demo --fast --scenario scenarios/faults-imu-silence.toml --duration 14 --out "$OUT/fault" \
    --log-level warn > /dev/null 2>&1
"$PY" tests/python/mcap_check.py "$OUT/fault" --expect-fault imu_timeout
# Live: a WebSocket client subscribes to the demo's --foxglove server (port chosen by the OS,
# read from the demo's output) and receives /can/IMU_TILT and /controller while it runs.
"$PY" tests/python/foxglove_ws.py "$GW" "$OUT/live" 6
"$PY" tests/python/mcap_check.py "$OUT/live"
