#!/usr/bin/env python3
"""QGroundControl's connect sequence against the real gateway (`wipcar-gateway demo`, real time),
played with pymavlink in QGC's order and with QGC's timeouts, and two gateways with two system
ids seen as two vehicles.

The order is QGC's `InitialConnectStateMachine` (src/Vehicle/InitialConnectStateMachine.cc):
first HEARTBEAT -> REQUEST_MESSAGE AUTOPILOT_VERSION -> REQUEST_MESSAGE PROTOCOL_VERSION ->
component metadata (REQUEST_MESSAGE COMPONENT_METADATA, then the deprecated
COMPONENT_INFORMATION) -> standard modes (REQUEST_MESSAGE AVAILABLE_MODES) -> PARAM_REQUEST_LIST
-> MISSION_REQUEST_LIST of the mission, the geofence and the rally points (QGC skips the last two
without the MISSION_FENCE / MISSION_RALLY capability bits, which this vehicle does not claim;
other ground stations ask, so they are played too). QGC's timeouts (Vehicle.h, PlanManager.h,
ParameterManager.cc): a command's COMMAND_ACK within 3 s (_mavCommandAckTimeoutMSecs, then it
retries), the requested message within 3 s of the request, the first PARAM_VALUE within 5 s of
PARAM_REQUEST_LIST (_initialRequestTimeoutTimer), MISSION_COUNT / MISSION_ACK within 1.5 s
(_ackTimeoutMilliseconds). Every answer's time is printed.

Also: AUTOPILOT_VERSION's capability bits (MAVLINK2, PARAM_ENCODE_C_CAST, COMMAND_INT,
FLIGHT_TERMINATION; no mission bits) and that every PARAM_VALUE is REAL32 (the encoding claimed);
SYS_STATUS's PREARM_CHECK present and enabled, healthy while the heartbeat says armed; a mission
upload refused (MAV_MISSION_UNSUPPORTED) and a clear accepted; the second gateway (system id 7,
`[telemetry] system_id` in a --config file) sends its own system id and a different uid.

Usage: mavlink_qgc.py GATEWAY_BINARY WORKDIR
"""
import os
import socket
import subprocess
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import common as mav2  # noqa: E402

GW, WORK = sys.argv[1], sys.argv[2]
os.makedirs(WORK, exist_ok=True)
FAILURES, N = [], [0]

ACK_TIMEOUT = 3.0       # Vehicle::_mavCommandAckTimeoutMSecs
MESSAGE_TIMEOUT = 3.0   # the requested message, counted from the request
PARAM_FIRST = 5.0       # ParameterManager: _initialRequestTimeoutTimer
PLAN_ACK = 1.5          # PlanManager::_ackTimeoutMilliseconds


def check(cond, what):
    N[0] += 1
    print(("  ok   " if cond else "  FAIL ") + what)
    if not cond:
        FAILURES.append(what)
    return cond


class Gateway:
    """One `wipcar-gateway demo` sending to a UDP socket of ours (a ground station's 14550)."""

    def __init__(self, name, duration, config=None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        port = self.sock.getsockname()[1]
        args = [GW, "demo", "--duration", str(duration), "--mavlink", f"udpout:127.0.0.1:{port}",
                "--out", os.path.join(WORK, name), "--log-level", "warn"]
        if config is not None:
            path = os.path.join(WORK, f"{name}.toml")
            with open(path, "w") as f:
                f.write(config)
            args += ["--config", path]
        self.name = name
        self.proc = subprocess.Popen(args, stdout=open(os.path.join(WORK, f"{name}.stdout"), "w"),
                                     stderr=open(os.path.join(WORK, f"{name}.stderr"), "w"))
        # QGC's own ids: system 255, component MAV_COMP_ID_MISSIONPLANNER (190).
        self.mav = mav2.MAVLink(None, srcSystem=255, srcComponent=190)
        self.peer = None
        self.last_hb = 0.0
        self.log = []  # (time, message)

    def pump(self, seconds, until=None):
        """Receive for up to `seconds` (a GCS heartbeat at 1 Hz meanwhile); the first message
        `until` accepts, or None."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if self.peer is not None and time.monotonic() - self.last_hb >= 1.0:
                self.last_hb = time.monotonic()
                self.send(self.mav.heartbeat_encode(mav2.MAV_TYPE_GCS, mav2.MAV_AUTOPILOT_INVALID, 0, 0, 0))
            try:
                data, addr = self.sock.recvfrom(65536)
            except socket.timeout:
                if self.proc.poll() is not None:
                    return None
                continue
            self.peer = addr
            for m in self.mav.parse_buffer(data) or []:
                self.log.append((time.monotonic(), m))
                if until is not None and until(m):
                    return m
        return None

    def send(self, msg):
        self.sock.sendto(msg.pack(self.mav), self.peer)

    def request_message(self, sysid, msg_id, want=None):
        """QGC's Vehicle::requestMessage: COMMAND_LONG REQUEST_MESSAGE to component 1; returns
        (ack, ack seconds, message, message seconds)."""
        t0 = time.monotonic()
        self.send(self.mav.command_long_encode(sysid, 1, mav2.MAV_CMD_REQUEST_MESSAGE, 0, msg_id, 0, 0, 0, 0, 0, 0))
        got = {}

        def done(m):
            if m.get_type() == "COMMAND_ACK" and m.command == mav2.MAV_CMD_REQUEST_MESSAGE and "ack" not in got:
                got["ack"] = (m, time.monotonic() - t0)
            if want is not None and m.get_type() == want and "msg" not in got:
                got["msg"] = (m, time.monotonic() - t0)
            return "ack" in got and (want is None or "msg" in got)

        self.pump(max(ACK_TIMEOUT, MESSAGE_TIMEOUT), done)
        ack, ta = got.get("ack", (None, None))
        msg, tm = got.get("msg", (None, None))
        return ack, ta, msg, tm


def ms(t):
    return "none" if t is None else f"{t * 1000:.1f} ms"


# Both gateways at once: the QGC sequence on A (system id 7 from its configuration), and B with
# the default system id 1, to see that a ground station tells them apart.
a = Gateway("a", 25, config="[telemetry]\nsystem_id = 7\n")
b = Gateway("b", 20)
hb = a.pump(30, lambda m: m.get_type() == "HEARTBEAT")
if not check(hb is not None, "HEARTBEAT from gateway A"):
    a.proc.kill()
    b.proc.kill()
    sys.exit("no heartbeat; stderr: " + open(os.path.join(WORK, "a.stderr")).read()[-2000:])
SYS = hb.get_srcSystem()
check(SYS == 7 and hb.get_srcComponent() == 1, f"A is system 7 ([telemetry] system_id), component 1 (got {SYS})")
a.send(a.mav.heartbeat_encode(mav2.MAV_TYPE_GCS, mav2.MAV_AUTOPILOT_INVALID, 0, 0, 0))

# 1. AUTOPILOT_VERSION
ack, ta, ver, tv = a.request_message(SYS, mav2.MAVLINK_MSG_ID_AUTOPILOT_VERSION, "AUTOPILOT_VERSION")
check(ack is not None and ack.result == mav2.MAV_RESULT_ACCEPTED and ta <= ACK_TIMEOUT,
      f"REQUEST_MESSAGE AUTOPILOT_VERSION acked ACCEPTED in {ms(ta)} (QGC waits {ACK_TIMEOUT} s)")
check(ver is not None and tv <= MESSAGE_TIMEOUT, f"AUTOPILOT_VERSION in {ms(tv)}")
caps = ver.capabilities if ver is not None else 0
want = (mav2.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mav2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
        | mav2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | mav2.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION)
check(caps == want, f"capabilities {caps:#x} = MAVLINK2 | PARAM_ENCODE_C_CAST | COMMAND_INT | FLIGHT_TERMINATION "
      f"({want:#x}; no mission bits, no SET_POSITION_TARGET without remote driving)")
uid_a = ver.uid if ver is not None else 0
check(uid_a != 0, f"uid {uid_a:#018x} is set")

# The second gateway (asked between two of A's steps, as QGC serves vehicles side by side): its
# own system id, another uid.
hb_b = b.pump(30, lambda m: m.get_type() == "HEARTBEAT")
sys_b = hb_b.get_srcSystem() if hb_b is not None else None
check(sys_b == 1, f"gateway B is system 1 (default), A is {SYS}: two vehicles")
b.send(b.mav.heartbeat_encode(mav2.MAV_TYPE_GCS, mav2.MAV_AUTOPILOT_INVALID, 0, 0, 0))
_, _, ver_b, _ = b.request_message(1, mav2.MAVLINK_MSG_ID_AUTOPILOT_VERSION, "AUTOPILOT_VERSION")
uid_b = ver_b.uid if ver_b is not None else 0
check(ver_b is not None and uid_b not in (0, uid_a), f"B's uid {uid_b:#018x} differs from A's {uid_a:#018x}")

# 2. PROTOCOL_VERSION
# pymavlink 2.4.50's common.xml no longer has PROTOCOL_VERSION (deprecated, still asked for by
# QGC): it arrives as UNKNOWN_300 with the raw frame, checked here by hand (CRC_EXTRA 217).
ack, ta, pv, tv = a.request_message(SYS, 300, "UNKNOWN_300")
check(ack is not None and ack.result == mav2.MAV_RESULT_ACCEPTED and ta <= ACK_TIMEOUT,
      f"REQUEST_MESSAGE PROTOCOL_VERSION acked ACCEPTED in {ms(ta)}")
versions = None
if pv is not None:
    from pymavlink.generator.mavcrc import x25crc
    frame = bytes(pv.data)
    plen = frame[1]
    crc = x25crc(frame[1:10 + plen])
    crc.accumulate(bytes([217]))
    payload = frame[10:10 + plen] + bytes(22 - plen)
    if crc.crc == int.from_bytes(frame[10 + plen:12 + plen], "little"):
        versions = tuple(int.from_bytes(payload[i:i + 2], "little") for i in (0, 2, 4))
check(versions == (200, 200, 200) and tv <= MESSAGE_TIMEOUT,
      f"PROTOCOL_VERSION (CRC valid) version/min/max {versions} in {ms(tv)} (else QGC falls back to MAVLink 1)")

# 3. Component metadata, 4. standard modes: UNSUPPORTED at once, no warning text.
n_texts = sum(1 for _, m in a.log if m.get_type() == "STATUSTEXT")
for name, mid in [("COMPONENT_METADATA", 397), ("COMPONENT_INFORMATION", 395), ("AVAILABLE_MODES", 435)]:
    ack, ta, _, _ = a.request_message(SYS, mid)
    check(ack is not None and ack.result == mav2.MAV_RESULT_UNSUPPORTED and ta <= ACK_TIMEOUT,
          f"REQUEST_MESSAGE {name} acked UNSUPPORTED in {ms(ta)} (QGC moves on at the ack)")
texts = [m.text for _, m in a.log if m.get_type() == "STATUSTEXT"][n_texts:]
check(not any("cannot be requested" in t for t in texts), f"no STATUSTEXT for them ({texts})")

# 5. Parameters (QGC: target component MAV_COMP_ID_ALL).
t0 = time.monotonic()
a.send(a.mav.param_request_list_encode(SYS, 0))
params, count, first, types = {}, None, None, set()
end = time.monotonic() + 10
while time.monotonic() < end and (count is None or len(params) < count):
    p = a.pump(0.5, lambda m: m.get_type() == "PARAM_VALUE")
    if p is not None:
        first = first if first is not None else time.monotonic() - t0
        count = p.param_count
        params[p.param_index] = p.param_id
        types.add(p.param_type)
t_all = time.monotonic() - t0
check(first is not None and first <= PARAM_FIRST, f"first PARAM_VALUE in {ms(first)} (QGC waits {PARAM_FIRST} s)")
check(count is not None and sorted(params) == list(range(count)),
      f"whole parameter list: {len(params)} of {count} in {ms(t_all)}")
check(types == {mav2.MAV_PARAM_TYPE_REAL32}, f"every PARAM_VALUE REAL32 (C-cast encoding claimed): {types}")

# 6.-8. Mission, geofence, rally: MISSION_COUNT 0 of that type, at once; QGC acks the download.
for name, mt in [("mission", mav2.MAV_MISSION_TYPE_MISSION), ("geofence", mav2.MAV_MISSION_TYPE_FENCE),
                 ("rally", mav2.MAV_MISSION_TYPE_RALLY)]:
    t0 = time.monotonic()
    a.send(a.mav.mission_request_list_encode(SYS, 1, mt))
    c = a.pump(PLAN_ACK, lambda m: m.get_type() in ("MISSION_COUNT", "MISSION_ACK"))
    dt = time.monotonic() - t0 if c is not None else None
    check(c is not None and c.get_type() == "MISSION_COUNT" and c.count == 0 and c.mission_type == mt
          and c.target_system == 255 and c.target_component == 190 and dt <= PLAN_ACK,
          f"{name} list: MISSION_COUNT 0 of type {mt} to 255/190 in {ms(dt)} (QGC waits {PLAN_ACK} s)")
    a.send(a.mav.mission_ack_encode(SYS, 1, mav2.MAV_MISSION_ACCEPTED, mt))

# Plan upload and clear (QGC's Plan view "Upload" / "Clear vehicle").
t0 = time.monotonic()
a.send(a.mav.mission_count_encode(SYS, 1, 2, mav2.MAV_MISSION_TYPE_MISSION))
r = a.pump(PLAN_ACK, lambda m: m.get_type() in ("MISSION_ACK", "MISSION_REQUEST_INT", "MISSION_REQUEST"))
check(r is not None and r.get_type() == "MISSION_ACK" and r.type == mav2.MAV_MISSION_UNSUPPORTED,
      f"upload of 2 items refused: MISSION_ACK UNSUPPORTED in {ms(time.monotonic() - t0 if r else None)}")
t0 = time.monotonic()
a.send(a.mav.mission_clear_all_encode(SYS, 1, mav2.MAV_MISSION_TYPE_ALL))
r = a.pump(PLAN_ACK, lambda m: m.get_type() == "MISSION_ACK")
check(r is not None and r.type == mav2.MAV_MISSION_ACCEPTED,
      f"clear all: MISSION_ACK ACCEPTED in {ms(time.monotonic() - t0 if r else None)}")

# SYS_STATUS and "Ready": PREARM_CHECK present and enabled; healthy in every status sent while
# the heartbeat says armed (the demo arms on its own).
a.pump(40, lambda m: m.get_type() == "HEARTBEAT" and m.base_mode & mav2.MAV_MODE_FLAG_SAFETY_ARMED)
a.pump(2.5)
PRE = mav2.MAV_SYS_STATUS_PREARM_CHECK
ss = [m for _, m in a.log if m.get_type() == "SYS_STATUS"]
check(len(ss) >= 3 and all(m.onboard_control_sensors_present & PRE and m.onboard_control_sensors_enabled & PRE
                           for m in ss), f"{len(ss)} SYS_STATUS: PREARM_CHECK present and enabled")
gyro = mav2.MAV_SYS_STATUS_SENSOR_3D_GYRO
check(all(m.onboard_control_sensors_present & gyro for m in ss), "IMU present (3D gyro)")
state, armed_status = None, []
for _, m in a.log:
    if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == SYS:
        state = m.custom_mode
    elif m.get_type() == "SYS_STATUS" and state == 2:
        armed_status.append(m)
check(len(armed_status) >= 1 and all(m.onboard_control_sensors_health & PRE for m in armed_status),
      f"PREARM_CHECK healthy in the {len(armed_status)} SYS_STATUS while armed")

for g in (a, b):
    g.pump(60)  # until the demo ends
    try:
        g.proc.wait(timeout=60)
    except subprocess.TimeoutExpired:
        g.proc.kill()
    check(g.proc.returncode == 0, f"demo {g.name} exits 0 (got {g.proc.returncode})")
print(f"{N[0] - len(FAILURES)}/{N[0]} checks passed")
sys.exit(1 if FAILURES else 0)
