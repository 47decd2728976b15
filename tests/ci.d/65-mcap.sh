#!/usr/bin/env bash
# Stage 65: run.mcap read by an independent reader (the Python `mcap` package) and validated
# with jsonschema (tests/python/mcap_check.py): `/can/raw` has one message per can.log line,
# the same frames in order at the same times; `/controller` and `/truth` one per run.csv row;
# every message validates against its channel's JSON Schema; `/can/IMU_TILT` equals cantools'
# decoding of the frames, its schema has the DBC's units and ranges; `/mavlink/<MSG>` has
# telemetry.tlog's packets (pymavlink), per message name, with their header fields. On the paper's scenario,
# on an injected fault (a fault's messages validate too), the live --foxglove server (a
# WebSocket client receives /can/IMU_TILT and /controller during a paced demo), and `run` (the
# service) on the bus clock and on the monotonic clock against wipcar-sim-ecu.
set -euo pipefail
cd "$(dirname "$0")/../.."
. tests/ci-profile.sh
PY=${WIPCAR_PYTHON:-.venv/bin/python}
cargo build --locked -q --profile "$CI_PROFILE" -p wipcar-gateway -p wipcar-sim-ecu
GW=$CI_BIN_DIR/wipcar-gateway
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT

"$GW" demo --fast --out "$OUT/paper" --log-level error > /dev/null
"$PY" tests/python/mcap_check.py "$OUT/paper" --layouts docs/layouts --exact-mavlink-times
"$GW" demo --fast --scenario scenarios/faults-imu-silence.toml --duration 14 --out "$OUT/fault" \
    --log-level warn > /dev/null 2>&1
"$PY" tests/python/mcap_check.py "$OUT/fault" --expect-fault imu_timeout --exact-mavlink-times
# The vehicle as a second process (socketcand), lockstep: run.mcap from the gateway's side.
"$GW" demo --fast --bus tcp://127.0.0.1:0 --duration 3 --out "$OUT/xproc" --log-level error > /dev/null
"$PY" tests/python/mcap_check.py "$OUT/xproc" --no-truth --exact-mavlink-times
# `study paper` (offline, no bus): each controller's directory has its run.mcap, one
# /controller and /truth per run.csv row, its messages valid against their schemas.
"$GW" study paper --out "$OUT/study" > /dev/null
for c in neural-adaptive pd computed-torque; do
    "$PY" tests/python/mcap_check.py "$OUT/study/$c" --offline
done
# Live: a WebSocket client subscribes to the demo's --foxglove server (port chosen by the OS,
# read from the demo's output) and receives /can/IMU_TILT and /controller while it runs.
"$PY" tests/python/foxglove_ws.py "$GW" "$OUT/live" 6
"$PY" tests/python/mcap_check.py "$OUT/live"

# `run` (the service) with [log] dir, against wipcar-sim-ecu serving socketcand: on the bus
# clock (lockstep, 3 s of simulated time) and on the monotonic clock (the vehicle's path; the
# run ends when the vehicle's process closes the bus, else SIGTERM after 10 s).
SIM=$CI_BIN_DIR/wipcar-sim-ecu
# start_sim DIR SIM_ARGS...: wipcar-sim-ecu serving socketcand on a free port; sets $sim (its
# pid) and $addr (tcp://HOST:PORT, read from its output).
start_sim() {
    local d=$1; shift
    mkdir -p "$d"
    "$SIM" --bus tcp://127.0.0.1:0 --out "$d/sim" "$@" > "$d/sim.txt" 2>&1 &
    sim=$!
    addr=""
    for _ in $(seq 300); do
        addr=$(grep -o 'tcp://[0-9.]*:[0-9]*' "$d/sim.txt" | head -1 || true)
        [ -n "$addr" ] && break
        kill -0 $sim 2>/dev/null || break
        sleep 0.1
    done
    [ -n "$addr" ] || { echo "65-mcap: wipcar-sim-ecu did not listen: $(cat "$d/sim.txt")"; exit 1; }
}
# gateway_toml DIR CLOCK_SOURCE EXTRA: the service's configuration against $addr (EXTRA: more
# TOML lines, e.g. a [log] section).
gateway_toml() {
    printf '[bus]\ninterface = "%s"\n[dbc]\npath = "%s/dbc/wipcar.dbc"\n[clock]\nsource = "%s"\n[arming]\nauto_arm = true\n%s\n[telemetry]\nmavlink = []\n' \
        "$addr" "$PWD" "$2" "$3" > "$1/gateway.toml"
}
service_run() { # DIR CLOCK_SOURCE SIM_ARGS...
    local d=$1 source=$2; shift 2
    start_sim "$d" "$@"
    gateway_toml "$d" "$source" "$(printf '[log]\ndir = "%s/log"\n' "$d")"
    "$GW" run --config "$d/gateway.toml" > "$d/gw.out" 2> "$d/gw.err" &
    local gw=$!
    wait $sim || { echo "65-mcap: wipcar-sim-ecu failed: $(tail -3 "$d/sim.txt")"; exit 1; }
    for _ in $(seq 100); do kill -0 $gw 2>/dev/null || break; sleep 0.1; done
    kill -TERM $gw 2>/dev/null || true
    wait $gw || { echo "65-mcap: run failed: $(tail -3 "$d/gw.err")"; exit 1; }
    grep -q "run.mcap\|stopped after" "$d/gw.err"
}
service_run "$OUT/run-bus" bus --clock lockstep --fast --duration 3
"$PY" tests/python/mcap_check.py "$OUT/run-bus/log" --no-truth
service_run "$OUT/run-mono" monotonic --clock wall --duration 3
"$PY" tests/python/mcap_check.py "$OUT/run-mono/log" --no-truth --live

# `run --foxglove` with no [log] dir (no can.log, no run.mcap file): the bus channels are
# served live all the same (a WebSocket client receives /can/IMU_TILT and /controller), and
# the service writes no file (none in its working directory, the only place left to it).
d=$OUT/run-fox
start_sim "$d" --clock wall --duration 8
gateway_toml "$d" monotonic ""
mkdir -p "$d/cwd"
# (The binary, the interpreter and the script by absolute path: CI's are relative to the root.)
root=$PWD gw_abs=$(realpath "$GW") py_abs=$(cd "$(dirname "$PY")" && pwd)/$(basename "$PY")  # not resolved: a venv's python is a link
(cd "$d/cwd" && "$py_abs" "$root/tests/python/foxglove_ws.py" --cmd "$gw_abs" run --config "$d/gateway.toml" --foxglove 127.0.0.1:0)
wait $sim || { echo "65-mcap: wipcar-sim-ecu failed: $(tail -3 "$d/sim.txt")"; exit 1; }
[ -z "$(ls -A "$d/cwd")" ] || { echo "65-mcap: run without [log] dir wrote $(ls -A "$d/cwd")"; exit 1; }
