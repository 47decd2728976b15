#!/usr/bin/env python3
"""Ground-station checks of the wipcar MAVLink service with pymavlink, a real client.

Runs the fake-vehicle harness (gateway/examples/mavlink_fake_vehicle.rs) or any binary that
prints the same ready line, talks to it over udpin, tcpin (two clients at once; one behind 20
idle clients that never read or write), a pty "serial" link and a signed link, and checks:
heartbeat fields; the whole parameter list; set, read back, refusals, persistence across a
restart; arm accepted when healthy and denied with the reason when faulted; emergency stop;
unknown commands answered UNSUPPORTED; message interval changed and measured; legacy
REQUEST_DATA_STREAM; signed link (unsigned / wrongly signed PARAM_SET refused, signed accepted);
telemetry.tlog read back by mavlogdump.py.

Usage: mavlink_gcs.py HARNESS_BINARY WORKDIR
Exit status 0 when every check passed; each failure is printed with what was expected.
"""
import json
import os
import pty
import re
import socket
import subprocess
import sys
import time
import tty

os.environ["MAVLINK20"] = "1"  # pymavlink: MAVLink 2 from the start (needed for signing)
from pymavlink import mavutil  # noqa: E402

HARNESS = sys.argv[1]
WORK = sys.argv[2]
os.makedirs(WORK, exist_ok=True)
FAILURES = []
CHECKS = []


def check(cond, what):
    CHECKS.append(what)
    if cond:
        print(f"  ok   {what}")
    else:
        print(f"  FAIL {what}")
        FAILURES.append(what)
    return cond


class Vehicle:
    """One harness process."""

    def __init__(self, *args):
        self.proc = subprocess.Popen(
            [HARNESS, *args],
            stdout=subprocess.PIPE,
            stderr=open(os.path.join(WORK, "harness.stderr"), "a"),
            text=True,
        )
        line = self.proc.stdout.readline()
        if not line:
            raise SystemExit(f"harness {HARNESS} exited before its ready line")
        self.ready = json.loads(line)
        assert self.ready["event"] == "ready", line
        self.links = {l["endpoint"].split(":")[0]: l["local"] for l in self.ready["links"]}

    def stop(self):
        self.proc.terminate()
        out, _ = self.proc.communicate(timeout=20)
        check(self.proc.returncode == 0, f"harness exits 0 on SIGTERM (got {self.proc.returncode})")
        done = [json.loads(l) for l in out.splitlines() if l.strip()]
        return done[-1] if done else {}


def connect(url, **kw):
    m = mavutil.mavlink_connection(url, source_system=255, source_component=190, **kw)
    return m


def gcs_heartbeat(m):
    m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)


TEXTS = {}  # connection -> STATUSTEXTs seen while waiting for something else


def wait(m, type_, timeout=5.0, cond=lambda x: True):
    end = time.time() + timeout
    while time.time() < end:
        msg = m.recv_match(blocking=True, timeout=max(0.05, end - time.time()))
        if msg is None:
            continue
        if msg.get_type() == "STATUSTEXT":
            TEXTS.setdefault(id(m), []).append(msg.text)
        if msg.get_type() == type_ and cond(msg):
            return msg
    return None


def tlog_types(path):
    """Message counts by type of a tlog, read record by record (8-byte big-endian timestamp,
    then one MAVLink 2 packet, signed or not); a malformed record is an error."""
    from pymavlink.dialects.v20 import common
    data = open(path, "rb").read()
    counts, i = {}, 0
    while i < len(data):
        i += 8
        if data[i] != 0xFD:
            raise SystemExit(f"{path}: no MAVLink 2 packet at byte {i}")
        length, incompat = data[i + 1], data[i + 2]
        msgid = int.from_bytes(data[i + 7:i + 10], "little")
        name = common.mavlink_map[msgid].msgname if msgid in common.mavlink_map else f"UNKNOWN_{msgid}"
        counts[name] = counts.get(name, 0) + 1
        i += 10 + length + 2 + (13 if incompat & 1 else 0)
    return counts


def fetch_params(m, timeout=5.0):
    m.mav.param_request_list_send(1, 1)
    got = {}
    count = None
    end = time.time() + timeout
    while time.time() < end:
        p = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
        if p is None:
            continue
        count = p.param_count
        got[p.param_index] = p
        if len(got) == count:
            break
    return got, count


def set_param(m, name, value, timeout=3.0):
    m.mav.param_set_send(1, 1, name.encode(), value, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
    return wait(m, "PARAM_VALUE", timeout, lambda p: p.param_id == name)


def command(m, cmd, *params, timeout=3.0):
    p = list(params) + [0.0] * (7 - len(params))
    m.mav.command_long_send(1, 1, cmd, 0, *p)
    return wait(m, "COMMAND_ACK", timeout, lambda a: a.command == cmd)


def rate(m, type_, seconds):
    n = 0
    end = time.time() + seconds
    first = last = None
    while time.time() < end:
        msg = m.recv_match(type=type_, blocking=True, timeout=0.2)
        if msg is not None:
            n += 1
            t = time.time()
            first = first or t
            last = t
    if n < 2:
        return 0.0
    return (n - 1) / (last - first)


def texts_until(m, needle, timeout=3.0):
    """A STATUSTEXT containing needle, among those already seen or arriving within timeout."""
    seen = TEXTS.pop(id(m), [])
    for t in seen:
        if needle in t:
            return t, seen
    end = time.time() + timeout
    while time.time() < end:
        s = m.recv_match(type="STATUSTEXT", blocking=True, timeout=0.2)
        if s is not None:
            seen.append(s.text)
            if needle in s.text:
                return s.text, seen
    return None, seen


def main():
    params_file = os.path.join(WORK, "params.txt")
    tlog = os.path.join(WORK, "telemetry.tlog")
    for f in (params_file, tlog):
        if os.path.exists(f):
            os.remove(f)

    print("[1] udpin link: heartbeat, parameters, commands, rates")
    v = Vehicle("--mavlink", "udpin:127.0.0.1:0", "--mavlink", "tcpin:127.0.0.1:0",
                "--params", params_file, "--tlog", tlog)
    m = connect("udpout:" + v.links["udpin"])
    gcs_heartbeat(m)
    hb = wait(m, "HEARTBEAT", 5, lambda h: h.get_srcSystem() == 1)
    check(hb is not None, "HEARTBEAT received")
    if hb is None:
        raise SystemExit("no heartbeat: " + str(FAILURES))
    check(hb.get_srcComponent() == 1, f"HEARTBEAT from component 1 (got {hb.get_srcComponent()})")
    check(hb.type == mavutil.mavlink.MAV_TYPE_GROUND_ROVER, f"type GROUND_ROVER (got {hb.type})")
    check(hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_GENERIC, f"autopilot GENERIC (got {hb.autopilot})")
    check(hb.mavlink_version == 3, "mavlink_version 3")
    check(m.WIRE_PROTOCOL_VERSION == "2.0" or hb.get_msgbuf()[0] == 0xFD, "MAVLink 2 frames")
    hb = wait(m, "HEARTBEAT", 3, lambda h: h.system_status == mavutil.mavlink.MAV_STATE_STANDBY)
    check(hb is not None, "system_status STANDBY after start")
    check(hb is not None and not (hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED),
          "not armed in STANDBY")
    t0 = time.time()
    n_hb = 0
    while time.time() - t0 < 3.0:
        if wait(m, "HEARTBEAT", 1.5) is not None:
            n_hb += 1
    check(2 <= n_hb <= 4, f"HEARTBEAT at 1 Hz ({n_hb} in 3 s)")
    for t in ("SYS_STATUS", "ATTITUDE", "VFR_HUD", "LOCAL_POSITION_NED", "ACTUATOR_OUTPUT_STATUS",
              "NAMED_VALUE_FLOAT", "SYSTEM_TIME"):
        check(wait(m, t, 3) is not None, f"{t} streamed by default")
    ss = wait(m, "SYS_STATUS", 3)
    gyro = mavutil.mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    check(ss is not None and ss.onboard_control_sensors_health & gyro,
          "SYS_STATUS: IMU healthy")

    got, count = fetch_params(m)
    check(count is not None and len(got) == count and sorted(got) == list(range(count)),
          f"whole parameter list: {len(got)} of {count}, indices 0..count-1")
    names = [got[i].param_id for i in sorted(got)]
    check(all(0 < len(n) <= 16 for n in names), "parameter names 1..16 characters")
    check(len(set(names)) == len(names), "parameter names unique")
    check("GCS_TIMEOUT" in names and "LIM_SPEED" in names, "gateway and MAVLink parameters listed")

    p = set_param(m, "LIM_SPEED", 2.5)
    check(p is not None and abs(p.param_value - 2.5) < 1e-6, "PARAM_SET LIM_SPEED 2.5 answered with 2.5")
    m.mav.param_request_read_send(1, 1, b"LIM_SPEED", -1)
    p = wait(m, "PARAM_VALUE", 3, lambda x: x.param_id == "LIM_SPEED")
    check(p is not None and abs(p.param_value - 2.5) < 1e-6, "PARAM_REQUEST_READ by name reads 2.5")
    idx = names.index("LIM_SPEED")
    m.mav.param_request_read_send(1, 1, b"", idx)
    p = wait(m, "PARAM_VALUE", 3, lambda x: x.param_index == idx)
    check(p is not None and p.param_id == "LIM_SPEED" and abs(p.param_value - 2.5) < 1e-6,
          "PARAM_REQUEST_READ by index reads LIM_SPEED 2.5")
    p = set_param(m, "LIM_SPEED", 9.0)
    check(p is not None and abs(p.param_value - 2.5) < 1e-6,
          "out-of-range PARAM_SET answered with the old value")

    ack = command(m, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    check(ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED, "arm accepted when healthy")
    hb = wait(m, "HEARTBEAT", 3, lambda h: h.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    check(hb is not None and hb.system_status == mavutil.mavlink.MAV_STATE_ACTIVE,
          "HEARTBEAT armed flag and ACTIVE after arming")
    p = set_param(m, "CTL_K_TILT", 1000.0)
    check(p is not None and abs(p.param_value - 900.0) < 1e-3,
          "disarmed-only parameter refused while armed (old value answered)")
    p = set_param(m, "LIM_TORQUE", 150.0)
    check(p is not None and abs(p.param_value - 150.0) < 1e-3, "anytime parameter accepted while armed")
    ack = command(m, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    check(ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED, "disarm accepted")

    p = set_param(m, "SIM_FAULT", 1)  # IMU_TIMEOUT
    txt, seen = texts_until(m, "FAULT")
    check(txt is not None and "IMU_TIMEOUT" in txt, f"STATUSTEXT on the fault ({txt or seen})")
    ack = command(m, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    check(ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_DENIED,
          f"arm denied when faulted (result {ack and ack.result})")
    txt, seen = texts_until(m, "arm/disarm")
    check(txt is not None and "IMU_TIMEOUT" in txt, f"denial reason in STATUSTEXT ({txt or seen})")
    set_param(m, "SIM_FAULT", 0)
    check(wait(m, "HEARTBEAT", 3, lambda h: h.system_status == mavutil.mavlink.MAV_STATE_STANDBY)
          is not None, "back to STANDBY after the fault clears")

    ack = command(m, 31999)
    check(ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_UNSUPPORTED,
          "unknown command id answered UNSUPPORTED")
    ack = command(m, mavutil.mavlink.MAV_CMD_NAV_LAND)
    check(ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_UNSUPPORTED,
          "known but unsupported command answered UNSUPPORTED")

    ack = command(m, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 20000)
    check(ack is not None and ack.result == 0, "SET_MESSAGE_INTERVAL ATTITUDE 20 ms accepted")
    r = rate(m, "ATTITUDE", 2.0)
    check(40 <= r <= 60, f"ATTITUDE measured at {r:.1f} Hz (50 requested)")
    ack = command(m, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 30, -1)
    time.sleep(0.3)
    r = rate(m, "ATTITUDE", 1.0)
    check(ack is not None and ack.result == 0 and r == 0.0, f"ATTITUDE disabled ({r:.1f} Hz)")
    m.mav.request_data_stream_send(1, 1, mavutil.mavlink.MAV_DATA_STREAM_EXTRA1, 5, 1)
    r = rate(m, "ATTITUDE", 2.0)
    check(3.5 <= r <= 6.5, f"REQUEST_DATA_STREAM EXTRA1 5 Hz gives ATTITUDE at {r:.1f} Hz")
    ack = command(m, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 0)
    ack = command(m, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000)
    check(ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_DENIED,
          "SET_MESSAGE_INTERVAL of a message not streamed is DENIED")
    m.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
    av = wait(m, "AUTOPILOT_VERSION", 3)
    check(av is not None and av.capabilities & mavutil.mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
          "REQUEST_MESSAGE AUTOPILOT_VERSION answered (MAVLINK2 capability)")

    print("[2] tcpin: two clients at once")
    c1 = connect("tcp:" + v.links["tcpin"])
    c2 = connect("tcp:" + v.links["tcpin"])
    h1 = wait(c1, "HEARTBEAT", 4)
    h2 = wait(c2, "HEARTBEAT", 4)
    check(h1 is not None and h2 is not None, "both TCP clients receive HEARTBEAT")
    c2.mav.param_request_read_send(1, 1, b"LIM_SPEED", -1)
    p2 = wait(c2, "PARAM_VALUE", 3, lambda x: x.param_id == "LIM_SPEED")
    check(p2 is not None and abs(p2.param_value - 2.5) < 1e-6, "second TCP client reads a parameter")
    c1.close()
    c2.close()

    print("[2b] tcpin: 20 idle clients (never read, never write) do not lock out a ground station")
    host, port = v.links["tcpin"].rsplit(":", 1)
    idle = [socket.create_connection((host, int(port))) for _ in range(20)]
    t0 = time.time()
    g = connect("tcp:" + v.links["tcpin"])
    gcs_heartbeat(g)
    hb = wait(g, "HEARTBEAT", 5, lambda h: h.get_srcSystem() == 1)
    took = time.time() - t0
    check(hb is not None and took <= 5.0,
          f"pymavlink behind 20 idle TCP clients gets a HEARTBEAT within 5 s ({took:.2f} s)")
    g.close()
    for s in idle:
        s.close()

    ack = command(m, mavutil.mavlink.MAV_CMD_DO_FLIGHTTERMINATION, 1)
    check(ack is not None and ack.result == 0, "emergency stop (DO_FLIGHTTERMINATION 1) accepted")
    check(wait(m, "HEARTBEAT", 3, lambda h: h.system_status == mavutil.mavlink.MAV_STATE_EMERGENCY)
          is not None, "HEARTBEAT EMERGENCY after estop")
    ack = command(m, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    check(ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_DENIED, "arm denied in ESTOP")
    ack = command(m, mavutil.mavlink.MAV_CMD_DO_FLIGHTTERMINATION, 0)
    check(ack is not None and ack.result == 0, "e-stop reset (DO_FLIGHTTERMINATION 0) accepted")
    check(wait(m, "HEARTBEAT", 3, lambda h: h.system_status == mavutil.mavlink.MAV_STATE_STANDBY)
          is not None, "HEARTBEAT STANDBY after the reset (not armed)")
    m.close()
    done = v.stop()
    mv = done.get("mavlink", {})
    check(mv.get("params_set", 0) >= 3 and mv.get("params_refused", 0) >= 2,
          f"harness counted sets/refusals ({mv})")
    # 2 + 20 + 1 clients over the run, at most 16 at once: at least 5 closed to make room.
    check(mv.get("tcp_evicted", 0) >= 5, f"harness counted idle TCP clients evicted ({mv.get('tcp_evicted')})")
    # The tlog's writer drops entries (counted) rather than delay the service when the disk
    # stalls; section 6 needs every entry of this vehicle's log.
    check(mv.get("tlog_dropped", -1) == 0, f"no tlog entry dropped ({mv.get('tlog_dropped')})")

    print("[3] persistence across a restart")
    v = Vehicle("--mavlink", "udpin:127.0.0.1:0", "--params", params_file)
    m = connect("udpout:" + v.links["udpin"])
    gcs_heartbeat(m)
    m.mav.param_request_read_send(1, 1, b"LIM_SPEED", -1)
    p = wait(m, "PARAM_VALUE", 5, lambda x: x.param_id == "LIM_SPEED")
    check(p is not None and abs(p.param_value - 2.5) < 1e-6, "LIM_SPEED 2.5 loaded from the parameter file")
    m.mav.param_request_read_send(1, 1, b"LIM_TORQUE", -1)
    p = wait(m, "PARAM_VALUE", 5, lambda x: x.param_id == "LIM_TORQUE")
    check(p is not None and abs(p.param_value - 150.0) < 1e-3, "LIM_TORQUE 150 loaded from the parameter file")
    p = set_param(m, "GCS_TIMEOUT", 1.0)
    check(p is not None and abs(p.param_value - 1.0) < 1e-6, "GCS_TIMEOUT set to 1 s")
    TEXTS.pop(id(m), None)
    gcs_heartbeat(m)
    t0 = time.time()
    txt, seen = texts_until(m, "GCS link lost", timeout=4)
    check(txt is not None and "speed to zero" in txt and "(1.0 s)" in txt and time.time() - t0 < 2.5,
          f"GCS heartbeat timeout (1 s) reported with the zero-speed action ({txt or seen})")
    gcs_heartbeat(m)
    txt, seen = texts_until(m, "regained", timeout=3)
    check(txt is not None, f"GCS link regained on the next heartbeat ({txt or seen})")
    m.close()
    v.stop()

    print("[4] serial link over a pty")
    master, slave = pty.openpty()
    tty.setraw(master)
    v = Vehicle("--mavlink", "serial:" + os.ttyname(slave) + ":57600")
    os.set_blocking(master, False)
    parser = mavutil.mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    parser.robust_parsing = True
    msgs = []

    def pump(seconds):
        end = time.time() + seconds
        while time.time() < end:
            try:
                data = os.read(master, 4096)
            except BlockingIOError:
                time.sleep(0.02)
                continue
            for msg in parser.parse_buffer(data) or []:
                msgs.append(msg)

    pump(2.5)
    check(any(x.get_type() == "HEARTBEAT" for x in msgs), "HEARTBEAT over the serial link")
    # garbage, a truncated frame and a fake long header first: the link must survive them
    junk = bytes(range(256)) + b"\xfd\x09\x00\x00" + b"\xfd\xff" + bytes(300)
    os.write(master, junk)
    os.write(master, parser.param_request_read_encode(1, 1, b"LIM_SPEED", -1).pack(parser))
    pump(1.0)
    check(any(x.get_type() == "PARAM_VALUE" and x.param_id == "LIM_SPEED" for x in msgs),
          "PARAM_VALUE answered over the serial link (after garbage on it)")
    v.stop()
    os.close(master)
    os.close(slave)

    print("[5] signed link")
    key = bytes(range(32))
    keyfile = os.path.join(WORK, "signing.key")
    with open(keyfile, "w") as f:
        f.write(key.hex() + "\n")
    os.chmod(keyfile, 0o600)
    v = Vehicle("--mavlink", "udpin:127.0.0.1:0", "--key-file", keyfile)
    u = connect("udpout:" + v.links["udpin"])
    gcs_heartbeat(u)
    hb = wait(u, "HEARTBEAT", 5)
    check(hb is not None and hb.get_msgbuf()[2] & 1 and len(hb.get_msgbuf()) == 12 + 9 + 13,
          "vehicle frames are signed (incompat flag, 13-byte signature)")
    p = set_param(u, "LIM_SPEED", 1.5)
    check(p is not None and abs(p.param_value - 3.0) < 1e-6, "unsigned PARAM_SET refused (old value answered)")
    ack = command(u, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    check(ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_DENIED, "unsigned arm DENIED")
    u.close()
    w = connect("udpout:" + v.links["udpin"])
    w.setup_signing(bytes(32 * [0xAA]), sign_outgoing=True)
    gcs_heartbeat(w)
    w.mav.param_set_send(1, 1, b"LIM_SPEED", 1.5, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
    time.sleep(0.5)
    w.close()
    s = connect("udpout:" + v.links["udpin"])
    s.setup_signing(key, sign_outgoing=True)
    gcs_heartbeat(s)
    p = set_param(s, "LIM_SPEED", 1.5)
    check(p is not None and abs(p.param_value - 1.5) < 1e-6, "signed PARAM_SET accepted")
    ack = command(s, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    check(ack is not None and ack.result == 0, "signed arm accepted")
    s.close()
    done = v.stop()
    mv = done.get("mavlink", {})
    check(mv.get("rx_unsigned_refused", 0) >= 2, f"unsigned refusals counted ({mv.get('rx_unsigned_refused')})")
    check(mv.get("rx_bad_signature", 0) >= 1, f"wrong signatures counted ({mv.get('rx_bad_signature')})")

    print("[6] telemetry.tlog read by mavlogdump.py")
    # As a tlog (each record an 8-byte timestamp, then the packet). (With --no-timestamps
    # mavlogdump reads the timestamps as stream bytes: a 0xFD among them starts a bogus packet
    # that swallows real ones, which made single messages go missing now and then.)
    out = subprocess.run([sys.executable, os.path.join(os.path.dirname(sys.executable), "mavlogdump.py"),
                          tlog], capture_output=True, text=True, timeout=120)
    types = {}
    for t in re.findall(r"^[^{]*?: ([A-Z0-9_]+) \{", out.stdout, re.M):
        types[t] = types.get(t, 0) + 1
    check(out.returncode == 0, f"mavlogdump exits 0 ({out.stderr[-300:]})")
    for t in ("HEARTBEAT", "ATTITUDE", "PARAM_VALUE", "COMMAND_ACK", "STATUSTEXT"):
        check(types.get(t, 0) > 0, f"tlog has sent {t} ({types.get(t, 0)})")
    for t in ("PARAM_SET", "COMMAND_LONG", "PARAM_REQUEST_LIST"):
        check(types.get(t, 0) > 0, f"tlog has received {t} ({types.get(t, 0)})")
    # Record by record, read here strictly: mavlogdump saw every message, and nothing else.
    own = tlog_types(tlog)
    diff = {k: (types.get(k, 0), own.get(k, 0)) for k in set(types) | set(own) if types.get(k, 0) != own.get(k, 0)}
    check(not diff, f"mavlogdump read every one of the tlog's {sum(own.values())} records and nothing else "
          f"(differences, mavlogdump vs records: {diff})")
    with open(tlog, "rb") as f:
        head = f.read(9)
    ts = int.from_bytes(head[:8], "big")
    check(abs(ts / 1e6 - time.time()) < 3600 and head[8] == 0xFD,
          "tlog record = 8-byte big-endian unix µs + MAVLink 2 packet")

    print(f"{len(CHECKS) - len(FAILURES)}/{len(CHECKS)} checks passed")
    if FAILURES:
        print("FAILED:\n  " + "\n  ".join(FAILURES))
        sys.exit(1)


if __name__ == "__main__":
    main()
