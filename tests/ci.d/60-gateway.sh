#!/usr/bin/env bash
# Stage 60: the gateway's demo outputs checked by independent tools.
#  - `wipcar-gateway demo --fast` (paper scenario): summary.json has exactly the interface's
#    keys and the run is within the bounds; run.csv has the interface's columns in order;
#    cantools decodes every frame of can.log with dbc/wipcar.dbc (strict) and the Python CRC-8
#    checks every E2E checksum; pymavlink's mavlogdump reads telemetry.tlog (HEARTBEAT,
#    ATTITUDE present); the four figures are PNG files.
#  - the second vehicle's demo (dbc/duo.dbc, config/duo.toml), checked by tests/python/duo_check.py;
#  - the demo over the socketcand TCP bus with the vehicle as a second process
#    (wipcar-sim-ecu), in lockstep with the production timeouts: can.log identical to the
#    in-process run's, within the paper's bounds, no lost frame;
#  - the same on the wall clock as a timing benchmark (figures printed; fails only on a
#    functional error). It runs here, alone, rather than in the parallel nextest run, where
#    other tests' CPU load would be what it measures.
#  - `wipcar-gateway check` on a good and a bad configuration.
#  - `wipcar-gateway bench` in check mode (the ci profile's build, 1 s runs: it runs end to end and prints
#    its figures; nothing is asserted on wall-clock time; bench/gateway.sh gives the release
#    figures).
set -euo pipefail
cd "$(dirname "$0")/../.."
. tests/ci-profile.sh
PY=${WIPCAR_PYTHON:-.venv/bin/python}
cargo build --locked -q --profile "$CI_PROFILE" -p wipcar-gateway -p wipcar-sim-ecu
GW=$CI_BIN_DIR/wipcar-gateway
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT

"$PY" tests/python/wipcar_summary.py
"$GW" demo --fast --out "$OUT/demo" --log-level error > "$OUT/demo.txt"
grep -q "heading RMS error" "$OUT/demo.txt"

"$PY" - "$OUT/demo" <<'PYEOF'
import csv, json, struct, sys, pathlib
import cantools
d = pathlib.Path(sys.argv[1])
s = json.loads((d / "summary.json").read_text())
keys = {"scenario", "controller", "preset", "seed", "duration_s", "fell", "metrics", "bus", "timing", "clock", "faults", "final_state"}
assert set(s) == keys, set(s) ^ keys
assert set(s["metrics"]) == {"settle_s", "heading_rms_error_rad", "heading_max_abs_error_rad", "tilt_rms_rad",
    "tilt_max_abs_rad", "speed_max_abs_mps", "speed_rms_error_mps", "torque_max_abs_nm", "weight_norm_max"}, s["metrics"]
assert set(s["bus"]) == {"transport", "frames_rx", "frames_tx", "decode_errors", "e2e_errors", "timeouts"}
assert s["bus"]["transport"] == "inproc", s["bus"]
assert set(s["clock"]) == {"mode", "pace", "real_time_factor", "stalls", "longest_stall_ms"}, s["clock"]
assert {"control_rate_hz", "cycles", "overruns", "latency_us_p50", "latency_us_p99", "latency_us_max", "jitter_us_p99"} <= set(s["timing"])
assert s["clock"]["mode"] == "lockstep" and s["clock"]["pace"] is None, s["clock"]
assert s["preset"] == "default", s["preset"]
assert s["fell"] is False and s["metrics"]["heading_rms_error_rad"] < 0.05 and s["metrics"]["tilt_max_abs_rad"] < 0.05, s["metrics"]
cols = ("t,state,ref_heading,ref_tilt,ref_speed,meas_heading,meas_tilt,meas_heading_rate,meas_tilt_rate,meas_speed,"
        "true_heading,true_distance,true_tilt,true_heading_rate,true_speed,true_tilt_rate,cmd_torque_left,cmd_torque_right,"
        "applied_torque_left,applied_torque_right,disturbance_heading,disturbance_forward,disturbance_tilt,"
        "weight_norm_heading,weight_norm_tilt,cycle_latency_us").split(",")
with open(d / "run.csv") as f:
    r = csv.reader(f)
    assert next(r) == cols
    n = sum(1 for row in r if len(row) == len(cols))
assert n == s["timing"]["cycles"], (n, s["timing"]["cycles"])
db = cantools.database.load_file("dbc/wipcar.dbc", strict=True)
sys.path.insert(0, "tests/python")
from wipcar_e2e import e2e_crc   # written apart from the Rust crates
frames = 0
for line in (d / "can.log").read_text().splitlines():
    _, _, fr = line.split()
    ident, data = fr.split("#")
    ident, data = int(ident, 16), bytes.fromhex(data)
    m = db.get_message_by_frame_id(ident)
    m.decode(data)
    assert e2e_crc(ident, data) == data[0], line
    frames += 1
assert frames == s["bus"]["frames_rx"] + s["bus"]["frames_tx"], (frames, s["bus"])
for png in ("heading.png", "tilt.png", "velocity.png", "torques.png"):
    assert (d / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", png
print(f"60-gateway: summary keys, {n} run.csv rows, {frames} frames decoded by cantools with valid CRCs")
PYEOF

# The second vehicle (dbc/duo.dbc + config/duo.toml: both wheels in one command and one CAN FD
# status frame, float attitude on CAN FD, Motorola signals, Profiles 1A/1C/5), through the
# binary: within the paper's bounds, every frame decoded by cantools, every CRC by autosar-e2e.
"$GW" demo --fast --dbc dbc/duo.dbc --config config/duo.toml --out "$OUT/duo" \
  --mavlink udpout:127.0.0.1:9 --log-level error > "$OUT/duo.txt"
"$PY" tests/python/duo_check.py "$OUT/duo"

mavlogdump.py --types HEARTBEAT,ATTITUDE "$OUT/demo/telemetry.tlog" > "$OUT/tlog.txt"
grep -q HEARTBEAT "$OUT/tlog.txt"
grep -q ATTITUDE "$OUT/tlog.txt"
echo "60-gateway: mavlogdump read $(wc -l < "$OUT/tlog.txt") HEARTBEAT/ATTITUDE messages from telemetry.tlog"

# The demo over the socketcand TCP bus with the vehicle as a second process (wipcar-sim-ecu), in
# lockstep on the bus (SIM_CLOCK/SIM_SYNC of dbc/sim.dbc), unpaced, with the production timeouts
# (10 ms IMU, 20 ms motor watchdog) and no rerun: a host stall pauses both processes, so this is
# a functional check. Its can.log must be byte for byte the in-process --fast demo's above.
"$GW" demo --fast --bus tcp://127.0.0.1:0 --out "$OUT/tcp" --mavlink udpout:127.0.0.1:9 \
  --log-level error > "$OUT/tcp.txt"
cmp "$OUT/demo/can.log" "$OUT/tcp/can.log" \
  || { echo "60-gateway: TCP lockstep can.log differs from the in-process --fast can.log"; exit 1; }
"$PY" - "$OUT/tcp" <<'PYEOF'
import json, sys, pathlib
d = pathlib.Path(sys.argv[1])
s = json.loads((d / "summary.json").read_text())
m, b = s["metrics"], s["bus"]
assert s["clock"]["mode"] == "lockstep" and s["clock"]["pace"] is None and b["transport"] == "tcp", (s["clock"], b)
assert s["fell"] is False and s["faults"] == [], s
assert m["heading_rms_error_rad"] < 0.05 and m["tilt_max_abs_rad"] < 0.05, m
assert b["e2e_errors"] == 0 and b["decode_errors"] == 0 and b["timeouts"] == 0, b
print(f"60-gateway: TCP lockstep demo (two processes, production timeouts): can.log identical to in-process, "
      f"heading RMS {m['heading_rms_error_rad']:.4f} rad, {b['frames_rx']} frames in, {b['frames_tx']} out, "
      f"{s['clock']['real_time_factor']:.1f}x real time")
PYEOF

# The same two processes on the wall clock (--clock wall: free-running threads, the vehicle's
# timing), 20 s, as a timing benchmark: it prints latency, jitter, overruns, the host stalls its
# independent stall detector saw (summary.json clock.stalls, >= 10 ms) and, for a fault, what
# explains it (tests/python/wall_faults.py). With the production timeouts (10 ms IMU) a host
# that delays frames gets real timeouts on this 2-vCPU machine, as a vehicle would, and the
# delay need not show anywhere outside the gateway, so a fault is a figure. What must hold
# whatever the host does is checked: no lost or corrupt frame (E2E, decode), no crash, the 20 s
# run to the end, every fault failing closed (every wheel command on the bus torque-off while
# GW_STATE says FAULT or ESTOP), and, with no fault and no stall, the paper's bounds.
"$GW" demo --clock wall --bus tcp://127.0.0.1:0 --duration 20 --out "$OUT/wall" \
  --mavlink udpout:127.0.0.1:9 --log-level error > "$OUT/wall.txt"
"$PY" - "$OUT/wall" <<'PYEOF'
import json, sys, pathlib
d = pathlib.Path(sys.argv[1])
s = json.loads((d / "summary.json").read_text())
m, b, t, c = s["metrics"], s["bus"], s["timing"], s["clock"]
assert c["mode"] == "wall" and b["transport"] == "tcp", (c, b)
assert b["e2e_errors"] == 0 and b["decode_errors"] == 0, b   # a lost frame breaks its E2E counter sequence
assert t["cycles"] >= 9900, t   # the 20 s ran to the end (a fault keeps the fallback cycle going)
sys.path.insert(0, "tests/python")
import wall_faults
gap = wall_faults.largest_gaps(d / "can.log")[0x080] / 1e3
print(f"60-gateway: bench, TCP two-process demo on the wall clock, 20 s, production timeouts: "
      f"latency p50 {t['latency_us_p50']:.0f} us, p99 {t['latency_us_p99']:.0f} us, max {t['latency_us_max']:.0f} us, "
      f"jitter p99 {t['jitter_us_p99']:.0f} us, {t['overruns']} overruns in {t['cycles']} cycles; "
      f"host stalls seen {c['stalls']} (longest {c['longest_stall_ms']:.1f} ms); largest IMU_TILT gap {gap * 1e3:.1f} ms; "
      f"fell {s['fell']}, faults {[f['kind'] for f in s['faults']]}")
wall_faults.selftest()
_, why = wall_faults.explain(s, d / "can.log")
problems, figure = wall_faults.torque_off_problems(s, d / "can.log")
print(f"60-gateway: bench: {why}; {figure}")
assert not problems, "; ".join(problems)
if not s["faults"] and c["stalls"] == 0:
    assert s["fell"] is False, "a fall with no fault and no host stall seen"
    assert m["heading_rms_error_rad"] < 0.05 and m["tilt_max_abs_rad"] < 0.05, m
PYEOF

cat > "$OUT/good.toml" <<TOML
[bus]
interface = "inproc"
[dbc]
path = "$PWD/dbc/wipcar.dbc"
TOML
"$GW" check --config "$OUT/good.toml"
printf '[bus]\ninterface = "inproc"\n[dbc]\npath = "%s/dbc/wipcar.dbc"\n[limits]\ntorque = 1\n' "$PWD" > "$OUT/bad.toml"
if "$GW" check --config "$OUT/bad.toml" 2> "$OUT/bad.txt"; then
  echo "60-gateway: check accepted a bad config"; exit 1
fi
grep -q "limits.torque" "$OUT/bad.txt"
[ "$(wc -l < "$OUT/bad.txt")" -eq 1 ]

"$GW" bench --seconds 1 --repeat 1 --log-level error > "$OUT/bench.txt"
cat "$OUT/bench.txt"
grep -q "demo --fast --no-mcap, 30 s paper scenario" "$OUT/bench.txt"
grep -q "demo --fast (with run.mcap), the same: .*run.mcap costs" "$OUT/bench.txt"
grep -q "demo (paced at 1x), 5 s of the paper scenario, the whole command: .* with run.mcap" "$OUT/bench.txt"
# study reproduce (10 s of the paper's scenario; the table's rows from the runs' summary.json):
# the paper's gains hold at 10 kHz without delay (tilt within 1 urad after settling, measured
# 0.47 urad), not in the gateway's 500 Hz loop over the bus (heading RMS 1.8 rad, weights on
# their bound); the defaults hold there (measured heading RMS 3.0 mrad, max |tilt| 57 urad).
"$GW" study reproduce --duration 10 --out "$OUT/reproduce" > "$OUT/reproduce.txt"
"$PY" - "$OUT/reproduce" <<'PYEOF'
import json, pathlib, sys
d = pathlib.Path(sys.argv[1])
for f in ("reproduce.md", "heading.png", "tilt.png", "velocity.png", "torques.png"):
    assert (d / f).stat().st_size > 0, f
table = (d / "reproduce.md").read_text()
assert table.count("\n| ") == 6, table  # header, rule, four runs
def m(sub):
    s = json.loads((d / sub / "summary.json").read_text())
    return s, s["metrics"]
s, paper = m("paper-conditions/neural-adaptive")
assert s["preset"] == "paper" and not s["fell"] and paper["tilt_max_abs_rad"] < 1e-6 and paper["heading_rms_error_rad"] < 0.0015, paper
s, pd = m("paper-conditions/pd")
assert not s["fell"] and pd["tilt_max_abs_rad"] < 3e-5, pd
s, gp = m("gateway-paper")
assert s["preset"] == "paper" and gp["heading_rms_error_rad"] > 0.5 and gp["weight_norm_max"] > 399, gp
s, gd = m("gateway-default")
assert s["preset"] == "default" and not s["fell"], s
assert gd["heading_rms_error_rad"] < 0.005 and gd["tilt_max_abs_rad"] < 1e-4, gd
print(f"60-gateway: study reproduce: paper gains at 10 kHz tilt max {paper['tilt_max_abs_rad']:.2e} rad, "
      f"in the gateway loop heading RMS {gp['heading_rms_error_rad']:.2f} rad; defaults heading RMS "
      f"{gd['heading_rms_error_rad']:.4f} rad, tilt max {gd['tilt_max_abs_rad']:.1e} rad")
PYEOF
# Every run directory of it has its run.mcap: the offline runs' (no bus) and the gateway
# loop's (against its can.log, run.csv and schemas).
for sub in paper-conditions/neural-adaptive paper-conditions/pd; do
    "$PY" tests/python/mcap_check.py "$OUT/reproduce/$sub" --offline
done
for sub in gateway-paper gateway-default; do
    "$PY" tests/python/mcap_check.py "$OUT/reproduce/$sub"
done

echo "60-gateway: 7 passed, 0 failed"
