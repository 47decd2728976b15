#!/usr/bin/env bash
# Stage 70, MAVLink: real ground-station clients against the MAVLink service of wipcar-gateway,
# driven by the fake-vehicle harness (gateway/examples/mavlink_fake_vehicle.rs: a 500 Hz
# loop-like thread, a toy supervisor, the real service and links).
# - tests/python/mavlink_gcs.py (pymavlink): heartbeat fields, parameter list/set/read/refusals/
#   persistence, arm accepted / denied with reason, estop, UNSUPPORTED, message interval changed
#   and measured, REQUEST_DATA_STREAM, two tcpin clients, a HEARTBEAT within 5 s behind 20 idle
#   tcpin clients, serial over a pty, signed link,
#   telemetry.tlog read back by mavlogdump.py;
# - tests/python/mavlink_mavproxy.py: MAVProxy headless connects, goes online, downloads and
#   saves every parameter with no error line.
# - tests/python/mavlink_demo.py: the real gateway (`wipcar-gateway demo`, real time, --mavlink
#   udpout to a pymavlink ground station): heartbeat, supervisor transitions as STATUSTEXT,
#   heartbeat flags follow the supervisor, parameter list, 50 Hz ATTITUDE measured, UNSUPPORTED,
#   the demo's telemetry.tlog read by mavlogdump.
# - tests/python/mavlink_qgc.py: QGroundControl's connect sequence in QGC's order against the real
#   gateway (AUTOPILOT_VERSION, PROTOCOL_VERSION, component metadata, standard modes, parameters,
#   mission / geofence / rally lists), every answer within QGC's timeouts; upload refused, clear
#   accepted; SYS_STATUS PREARM_CHECK; a second gateway with another system id and uid.
# The Rust property test (garbage on every endpoint) runs in the nextest step
# (gateway/tests/mavlink_fuzz.rs). Speed: bash bench/mavlink.sh (not run here).
set -euo pipefail
cd "$(dirname "$0")/../.."
. tests/ci-profile.sh
PY=${WIPCAR_PYTHON:?70-mavlink: WIPCAR_PYTHON is not set (tests/run-all.sh sets it to the venv python)}
"$PY" -c 'import pymavlink, MAVProxy' || { echo "70-mavlink: pymavlink/MAVProxy missing in $PY" >&2; exit 1; }
[ -x "$(dirname "$PY")/mavproxy.py" ] || { echo "70-mavlink: mavproxy.py missing next to $PY" >&2; exit 1; }
[ -x "$(dirname "$PY")/mavlogdump.py" ] || { echo "70-mavlink: mavlogdump.py missing next to $PY" >&2; exit 1; }
cargo build -p wipcar-gateway --example mavlink_fake_vehicle --bin wipcar-gateway --locked --quiet --profile "$CI_PROFILE"
BIN="$CI_BIN_DIR/examples/mavlink_fake_vehicle"
GW="$CI_BIN_DIR/wipcar-gateway"
for b in "$BIN" "$GW"; do [ -x "$b" ] || { echo "70-mavlink: $b was not built" >&2; exit 1; }; done
WORK=$(mktemp -d "${TMPDIR:-/tmp}/wipcar-mavlink.XXXXXX")
trap 'rm -rf "$WORK"' EXIT
timeout 300 "$PY" tests/python/mavlink_gcs.py "$BIN" "$WORK/gcs"
timeout 180 "$PY" tests/python/mavlink_mavproxy.py "$BIN" "$WORK/mavproxy"
timeout 180 "$PY" tests/python/mavlink_demo.py "$GW" "$WORK/demo"
timeout 180 "$PY" tests/python/mavlink_qgc.py "$GW" "$WORK/qgc"
