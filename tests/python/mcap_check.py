"""Reads a run directory's run.mcap with the `mcap` package (written apart from the Rust
crates) and checks it against the run's other files:

- `/can/raw` has exactly one message per can.log line, the same frames in the same order
  (id and data), and each message's log time is the line's timestamp up to one constant
  offset (0 in simulation; live, can.log is stamped with the wall clock and run.mcap with the
  monotonic clock, one time axis);
- `/truth` has one message per run.csv row (when run.csv has truth), its values those of the
  row's true_* columns, and `/controller` one per row, at the row's time;
- every message of every channel parses as JSON and validates against its channel's JSON
  Schema (`jsonschema`, draft 2020-12);
- `/can/<MESSAGE>` exists for the DBC messages seen in can.log, its schema names each signal's
  unit and range; every decoded `/can/IMU_TILT` value equals cantools' decoding of the frame;
- `/mavlink/<MSG>` holds telemetry.tlog's packets (read with pymavlink): as many in all and per
  message name, each with its direction and system/component ids, in the tlog's order per name
  (the sequence numbers match), and with --exact-mavlink-times (a run whose MAVLink core runs on
  simulated time) each at the tlog's time up to one constant offset.

- `/controller`'s weight norms and limited torques are run.csv's columns of the same row;
- `--offline`: a study's run (no bus, no can.log, no telemetry.tlog): `/can/*`, `/mavlink/*`
  and `/log` are empty, `/controller`, `/truth` and `/supervisor` as above.

usage: mcap_check.py RUN_DIR [--dbc dbc/wipcar.dbc] [--no-truth] [--live] [--expect-fault CAUSE]
                    [--exact-mavlink-times] [--offline]
Prints one line of counts; exits non-zero with the reason on the first failure.
"""
import argparse
import csv
import json
import math
import pathlib
import sys

import jsonschema
from mcap.reader import make_reader


def fail(msg):
    print(f"mcap_check: FAIL: {msg}")
    sys.exit(1)


def check_layouts(d, first):
    """Every path the Foxglove and PlotJuggler layouts plot is a topic and field of the run."""
    import re
    fox = json.loads((d / "foxglove-run.json").read_text())
    paths = []
    for panel, cfg in fox["configById"].items():
        for p in cfg.get("paths", []):
            paths.append(p["value"])
        if "topicPath" in cfg:
            paths.append(cfg["topicPath"])
    for p in paths:
        topic, _, field = p.rpartition(".") if p.count(".") else (p, "", "")
        if topic not in first or (field and field not in first[topic]):
            fail(f"foxglove-run.json plots {p}: not in run.mcap")
    pj = (d / "plotjuggler-run.xml").read_text()
    for name in re.findall(r'<curve name="([^"]+)"', pj):
        topic, _, field = name.rpartition("/")
        if topic not in first or field not in first[topic]:
            fail(f"plotjuggler-run.xml plots {name}: not in run.mcap")
    print(f"mcap_check: layouts: {len(paths)} Foxglove paths and PlotJuggler curves all in run.mcap")


def check_mavlink(d, mav, exact_times):
    """/mavlink/<MSG> against telemetry.tlog, read with pymavlink."""
    from collections import Counter, defaultdict
    from pymavlink import mavutil
    tlog = d / "telemetry.tlog"
    if not tlog.is_file():
        if mav:
            fail(f"/mavlink has {len(mav)} messages and there is no telemetry.tlog")
        return
    conn = mavutil.mavlink_connection(str(tlog), dialect="common")
    packets = []
    while True:
        m = conn.recv_msg()
        if m is None:
            break
        packets.append((m._timestamp, m.get_type(), m.get_seq(), m.get_srcSystem(), m.get_srcComponent()))
    if len(mav) != len(packets):
        fail(f"/mavlink has {len(mav)} messages, telemetry.tlog {len(packets)} packets")
    theirs = Counter(p[1] for p in packets)
    ours = Counter(n for _, n, _ in mav)
    if theirs != ours:
        fail(f"/mavlink per message {dict(ours - theirs)} more, {dict(theirs - ours)} fewer than telemetry.tlog")
    by_name = defaultdict(list)
    for p in packets:
        by_name[p[1]].append(p)
    offsets = []
    for name in by_name:
        ms = [m for m in mav if m[1] == name]  # write order: the tap's order, the tlog's
        for (t_ns, _, obj), (t_s, _, seq, sysid, compid) in zip(ms, by_name[name]):
            if (obj["sequence"], obj["system_id"], obj["component_id"]) != (seq, sysid, compid):
                fail(f"/mavlink/{name} at {t_ns} ns: seq/sys/comp {obj['sequence']}/{obj['system_id']}/{obj['component_id']} != tlog {seq}/{sysid}/{compid}")
            if obj["direction"] not in ("to_gcs", "from_gcs"):
                fail(f"/mavlink/{name}: direction {obj['direction']!r}")
            offsets.append(t_s - t_ns / 1e9)
    if exact_times and offsets and max(offsets) - min(offsets) > 2e-6:
        fail(f"/mavlink log times off telemetry.tlog's by {min(offsets)}..{max(offsets)} s (expected one offset)")
    if not packets:
        fail("telemetry.tlog holds no packets")


def check_supervisor(supervisor, logs, expect_fault, need_log):
    """/supervisor is one chain of states from the run's first; an expected fault is in it
    (and, with need_log, named by a warning on /log)."""
    if not supervisor:
        fail("/supervisor: no messages")
    if supervisor[0]["transition_from"] not in (None, "init"):
        fail(f"/supervisor: the first message is not the run's first state: {supervisor[0]}")
    for prev, cur in zip(supervisor, supervisor[1:]):
        # One chain of states: each transition leaves the state the message before ended in.
        if cur["transition_from"] is not None and cur["transition_from"] != prev["state"]:
            fail(f"/supervisor: {cur} does not follow {prev}")
        if cur["transition_to"] is not None and cur["transition_to"] != cur["state"]:
            fail(f"/supervisor: a transition to {cur['transition_to']} left state {cur['state']}")
    if expect_fault:
        if not any(s["fault_cause"] == expect_fault for s in supervisor):
            fail(f"/supervisor: no fault {expect_fault}: {supervisor}")
        if need_log and not any(expect_fault in l["message"] and l["level"] >= 3 for l in logs):
            fail(f"/log: no warning naming {expect_fault}: {[l['message'] for l in logs]}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("run_dir")
    ap.add_argument("--dbc", default="dbc/wipcar.dbc")
    ap.add_argument("--no-truth", action="store_true", help="a run without a simulator's truth")
    ap.add_argument("--layouts", help="docs/layouts: every plotted path must be a field of this run.mcap")
    ap.add_argument("--live", action="store_true", help="a run on the monotonic clock (can.log on the wall clock)")
    ap.add_argument("--expect-fault", help="a fault cause /supervisor must report (and /log name)")
    ap.add_argument("--exact-mavlink-times", action="store_true",
                    help="the MAVLink core ran on simulated time: /mavlink log times = tlog times - one offset")
    ap.add_argument("--offline", action="store_true",
                    help="a study's run: no bus, no can.log, no telemetry.tlog")
    a = ap.parse_args()
    d = pathlib.Path(a.run_dir)
    path = d / "run.mcap"
    if not path.is_file():
        fail(f"{path}: missing")

    # can.log: "(sec.usec) iface ID#DATA", or "ID##FDATA" for a CAN FD frame (F: its flags).
    can_lines = []
    for line in ([] if a.offline else (d / "can.log").read_text().splitlines()):
        ts, _, fr = line.split()
        ident, data = fr.split("#", 1)
        fd = data.startswith("#")
        brs = fd and int(data[1], 16) & 1 == 1
        data = data[2:] if fd else data
        can_lines.append((round(float(ts.strip("()")) * 1e6), int(ident, 16), bytes.fromhex(data), fd, brs))

    with open(d / "run.csv") as f:
        rows = list(csv.DictReader(f))

    validators = {}
    first = {}
    per_topic = {}
    raw = []
    truth = []
    controller = []
    supervisor = []
    logs = []
    imu_tilt = []
    mav = []
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None:
            fail("no summary section (the file was not closed)")
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.message_encoding != "json":
                fail(f"{channel.topic}: message encoding {channel.message_encoding!r}, expected json")
            if schema is None or schema.encoding != "jsonschema":
                fail(f"{channel.topic}: no JSON Schema")
            v = validators.get(channel.id)
            if v is None:
                s = json.loads(schema.data)
                jsonschema.Draft202012Validator.check_schema(s)
                v = validators[channel.id] = (jsonschema.Draft202012Validator(s), s)
            try:
                obj = json.loads(message.data)
            except ValueError as e:
                fail(f"{channel.topic}: message at {message.log_time} ns is not JSON: {e}")
            err = next(iter(v[0].iter_errors(obj)), None)
            if err is not None:
                fail(f"{channel.topic}: message at {message.log_time} ns does not validate: {err.message}")
            per_topic[channel.topic] = per_topic.get(channel.topic, 0) + 1
            first.setdefault(channel.topic, obj)
            if channel.topic == "/can/raw":
                raw.append((message.log_time, message.sequence, obj))
            elif channel.topic == "/truth":
                truth.append((message.log_time, obj))
            elif channel.topic == "/controller":
                controller.append((message.log_time, obj))
            elif channel.topic == "/supervisor":
                supervisor.append(obj)
            elif channel.topic == "/log":
                logs.append(obj)
            elif channel.topic == "/can/IMU_TILT":
                imu_tilt.append((message.log_time, obj))
            elif channel.topic.startswith("/mavlink/"):
                mav.append((message.log_time, channel.topic[len("/mavlink/"):], obj))

    # /can/raw against can.log, frame by frame, in the file's write order.
    if len(raw) != len(can_lines):
        fail(f"/can/raw has {len(raw)} messages, can.log {len(can_lines)} lines")
    offset_us = raw[0][0] / 1e3 - can_lines[0][0] if raw else 0.0
    for i, ((t_ns, _, obj), (t_us, ident, data, fd, brs)) in enumerate(zip(raw, can_lines)):
        if (obj["id"], bytes.fromhex(obj["data"]), obj["dlc"], obj["fd"], obj["brs"]) != (ident, data, len(data), fd, brs):
            fail(f"/can/raw message {i}: id {obj['id']:#x} data {obj['data']} fd {obj['fd']} brs {obj['brs']} != can.log {ident:#x} {data.hex()} fd {fd} brs {brs}")
        if abs(t_ns / 1e3 - t_us - offset_us) > 1.0:
            fail(f"/can/raw message {i}: log time {t_ns} ns, can.log {t_us} us (offset {offset_us} us)")
    if not a.live and abs(offset_us) > 1.0:
        fail(f"/can/raw: log times {offset_us} us off can.log's simulated time")

    # /controller and /truth against run.csv.
    if len(controller) != len(rows):
        fail(f"/controller has {len(controller)} messages, run.csv {len(rows)} rows")
    controller.sort(key=lambda m: m[0])
    # run.csv's t is the scenario's time (since arming in a real-time demo): one offset.
    offset_s = controller[0][0] / 1e9 - float(rows[0]["t"]) if rows else 0.0
    if not a.live and abs(offset_s) > 1e-4:
        fail(f"/controller: log times {offset_s} s off run.csv's t")
    for i, ((t_ns, obj), row) in enumerate(zip(controller, rows)):
        if abs(t_ns / 1e9 - float(row["t"]) - offset_s) > 1e-4 or obj["state"] != row["state"]:
            fail(f"/controller message {i}: t {t_ns / 1e9} state {obj['state']} != run.csv {row['t']} {row['state']}")
        for k, col in (("weight_norm_heading", "weight_norm_heading"), ("weight_norm_tilt", "weight_norm_tilt"),
                       ("torque_limited_left", "cmd_torque_left"), ("torque_limited_right", "cmd_torque_right")):
            want = float(row[col])
            got = obj[k]
            same = (got is None and math.isnan(want)) or (got is not None and math.isclose(got, want, rel_tol=1e-12, abs_tol=1e-15))
            if not same:
                fail(f"/controller message {i}: {k} {got} != run.csv {col} {row[col]}")
    if a.no_truth:
        if truth:
            fail(f"/truth has {len(truth)} messages on a run without a simulator")
    else:
        if len(truth) != len(rows):
            fail(f"/truth has {len(truth)} messages, run.csv {len(rows)} rows")
        truth.sort(key=lambda m: m[0])
        for i, ((t_ns, obj), row) in enumerate(zip(truth, rows)):
            for k in ("heading", "tilt", "speed"):
                if not math.isclose(obj[k], float(row["true_" + k]), rel_tol=1e-12, abs_tol=1e-15):
                    fail(f"/truth message {i}: {k} {obj[k]} != run.csv true_{k} {row['true_' + k]}")

    if a.offline:
        # No bus and no ground station: their channels exist (the layouts open the file) and
        # are empty.
        busy = {t: n for t, n in per_topic.items()
                if t.startswith("/can/") or t.startswith("/mavlink/") or t == "/log"}
        if busy:
            fail(f"an offline run has messages on {busy}")
        check_supervisor(supervisor, logs, a.expect_fault, need_log=False)
        if a.layouts:
            check_layouts(pathlib.Path(a.layouts), first)
        topics = ", ".join(f"{t} {n}" for t, n in sorted(per_topic.items()))
        print(f"mcap_check: ok (offline): {len(controller)} cycles = run.csv rows; {topics}")
        return

    # The decoded channel against cantools, and the schema's units and ranges from the DBC.
    import cantools
    db = cantools.database.load_file(a.dbc, strict=True)
    m = db.get_message_by_name("IMU_TILT")
    tilt_frames = [(t, data) for (t, ident, data, _fd, _brs) in can_lines if ident == m.frame_id]
    if len(imu_tilt) != len(tilt_frames) or not imu_tilt:
        fail(f"/can/IMU_TILT has {len(imu_tilt)} messages, can.log {len(tilt_frames)} IMU_TILT frames")
    for (t_ns, obj), (_, data) in zip(imu_tilt, tilt_frames):
        ref = m.decode(data, decode_choices=False, scaling=True)
        for k, v in ref.items():
            if not math.isclose(obj[k], float(v), rel_tol=1e-9, abs_tol=1e-12):
                fail(f"/can/IMU_TILT at {t_ns}: {k} {obj[k]} != cantools {v}")
    tilt_schema = next(s for (_, s) in validators.values() if s.get("title") == "wipcar.dbc.IMU_TILT")
    for sig in m.signals:
        p = tilt_schema["properties"].get(sig.name)
        if p is None:
            fail(f"/can/IMU_TILT schema lacks signal {sig.name}")
        if sig.unit and p.get("unit") != sig.unit:
            fail(f"/can/IMU_TILT schema: {sig.name} unit {p.get('unit')!r}, DBC {sig.unit!r}")
        if sig.minimum is not None and p.get("dbc_minimum") != sig.minimum:
            fail(f"/can/IMU_TILT schema: {sig.name} dbc_minimum {p.get('dbc_minimum')}, DBC {sig.minimum}")
        if sig.maximum is not None and p.get("dbc_maximum") != sig.maximum:
            fail(f"/can/IMU_TILT schema: {sig.name} dbc_maximum {p.get('dbc_maximum')}, DBC {sig.maximum}")
        if "minimum" in p or "maximum" in p:
            fail(f"/can/IMU_TILT schema: {sig.name}: the DBC range is an annotation, not a constraint")

    check_supervisor(supervisor, logs, a.expect_fault, need_log=True)
    check_mavlink(d, mav, a.exact_mavlink_times)
    if a.layouts:
        check_layouts(pathlib.Path(a.layouts), first)

    topics = ", ".join(f"{t} {n}" for t, n in sorted(per_topic.items()))
    print(f"mcap_check: ok: {len(raw)} frames = can.log lines, {len(controller)} cycles = run.csv rows; {topics}")


if __name__ == "__main__":
    main()
