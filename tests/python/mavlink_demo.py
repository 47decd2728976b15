#!/usr/bin/env python3
"""The real gateway's MAVLink link, end to end: `wipcar-gateway demo` in real time (simulated
vehicle on the in-process bus, the real control loop and supervisor) with `--mavlink udpout:` to
a ground station made of a UDP socket and pymavlink's MAVLink 2 parser/encoder.

Checks: HEARTBEAT fields; the supervisor's state changes arrive as STATUSTEXT and every
heartbeat's armed flag / system_status follows the supervisor state; no link loss while the
GCS sends heartbeats; the whole parameter list; SET_MESSAGE_INTERVAL ATTITUDE 50 Hz
measured; an unknown command is answered UNSUPPORTED; telemetry.tlog of the demo read by
mavlogdump.py holds what was sent and received.

Usage: mavlink_demo.py GATEWAY_BINARY WORKDIR
"""
import os
import re
import socket
import subprocess
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import common as mav2  # noqa: E402

GW, WORK = sys.argv[1], sys.argv[2]
os.makedirs(WORK, exist_ok=True)
FAILURES, N = [], [0]


def check(cond, what):
    N[0] += 1
    print(("  ok   " if cond else "  FAIL ") + what)
    if not cond:
        FAILURES.append(what)


sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
sock.bind(("127.0.0.1", 0))
sock.settimeout(0.2)
port = sock.getsockname()[1]
out_dir = os.path.join(WORK, "demo")
demo = subprocess.Popen([GW, "demo", "--duration", "12", "--mavlink", f"udpout:127.0.0.1:{port}",
                         "--out", out_dir, "--log-level", "warn"],
                        stdout=open(os.path.join(WORK, "demo.stdout"), "w"),
                        stderr=open(os.path.join(WORK, "demo.stderr"), "w"))
mav = mav2.MAVLink(None, srcSystem=255, srcComponent=190)
peer = None
log = []  # (time, message)


last_hb = [0.0]


def pump(seconds, until=None):
    global peer
    end = time.time() + seconds
    while time.time() < end:
        if peer is not None and time.time() - last_hb[0] >= 1.0:  # a GCS heartbeat at 1 Hz
            last_hb[0] = time.time()
            sock.sendto(mav.heartbeat_encode(mav2.MAV_TYPE_GCS, mav2.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(mav), peer)
        try:
            data, addr = sock.recvfrom(65536)
        except socket.timeout:
            if demo.poll() is not None:
                return None
            continue
        peer = addr
        for m in mav.parse_buffer(data) or []:
            log.append((time.time(), m))
            if until is not None and until(m):
                return m
    return None


def send(msg):
    sock.sendto(msg.pack(mav), peer)


hb = pump(30, lambda m: m.get_type() == "HEARTBEAT")
check(hb is not None, "HEARTBEAT from the running demo")
if hb is None:
    demo.kill()
    sys.exit("no heartbeat from the demo; stderr: " + open(os.path.join(WORK, "demo.stderr")).read()[-2000:])
check(hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1, "system 1, component 1")
check(hb.type == mav2.MAV_TYPE_GROUND_ROVER and hb.autopilot == mav2.MAV_AUTOPILOT_GENERIC,
      "GROUND_ROVER / GENERIC")
send(mav.heartbeat_encode(mav2.MAV_TYPE_GCS, mav2.MAV_AUTOPILOT_INVALID, 0, 0, 0))
send(mav.param_request_list_encode(1, 1))
params = {}
count = None
end = time.time() + 8
while time.time() < end and (count is None or len(params) < count):
    p = pump(0.5, lambda m: m.get_type() == "PARAM_VALUE")
    if p is not None:
        count = p.param_count
        params[p.param_index] = p.param_id
check(count is not None and len(params) == count and sorted(params) == list(range(count)),
      f"whole parameter list of the gateway ({len(params)} of {count}: {sorted(params.values())})")
send(mav.command_long_encode(1, 1, mav2.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 30, 20000, 0, 0, 0, 0, 0))
ack = pump(3, lambda m: m.get_type() == "COMMAND_ACK" and m.command == mav2.MAV_CMD_SET_MESSAGE_INTERVAL)
check(ack is not None and ack.result == mav2.MAV_RESULT_ACCEPTED, "SET_MESSAGE_INTERVAL accepted")
t0 = time.time()
pump(2.0)
att = [t for t, m in log if t >= t0 and m.get_type() == "ATTITUDE"]
rate = (len(att) - 1) / (att[-1] - att[0]) if len(att) > 2 else 0.0
check(40 <= rate <= 60, f"ATTITUDE from the real loop at {rate:.1f} Hz (50 requested)")
send(mav.command_long_encode(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0))
ack = pump(3, lambda m: m.get_type() == "COMMAND_ACK" and m.command == 31999)
check(ack is not None and ack.result == mav2.MAV_RESULT_UNSUPPORTED, "unknown command UNSUPPORTED")
pump(30)  # until the demo ends
texts = [m.text for _, m in log if m.get_type() == "STATUSTEXT"]
check(any("-> ARMED" in t for t in texts), f"STATUSTEXT of the supervisor's transitions ({texts[:8]})")
status = {0: mav2.MAV_STATE_BOOT, 1: mav2.MAV_STATE_STANDBY, 2: mav2.MAV_STATE_ACTIVE, 3: mav2.MAV_STATE_CRITICAL,
          4: mav2.MAV_STATE_EMERGENCY}
hbs = [m for _, m in log if m.get_type() == "HEARTBEAT"]
consistent = all(bool(h.base_mode & mav2.MAV_MODE_FLAG_SAFETY_ARMED) == (h.custom_mode == 2)
                 and h.system_status == status.get(h.custom_mode) for h in hbs)
check(len(hbs) >= 8 and consistent,
      f"{len(hbs)} heartbeats: armed flag and system_status follow the supervisor state (custom_mode)")
lost = [t for t in texts if "GCS link lost" in t]
check(not lost, f"no GCS link loss while the GCS sends heartbeats at 1 Hz ({lost})")
demo.wait(timeout=60)
check(demo.returncode == 0, f"demo exits 0 (got {demo.returncode})")
tlog = os.path.join(out_dir, "telemetry.tlog")
dump = subprocess.run([sys.executable, os.path.join(os.path.dirname(sys.executable), "mavlogdump.py"), tlog],
                      capture_output=True, text=True, timeout=120)
types = set(re.findall(r"^[^{]*?: ([A-Z0-9_]+) \{", dump.stdout, re.M))
check(dump.returncode == 0 and {"HEARTBEAT", "ATTITUDE", "PARAM_VALUE", "COMMAND_ACK", "STATUSTEXT"} <= types,
      f"demo telemetry.tlog: sent messages read by mavlogdump ({sorted(types)})")
check({"PARAM_REQUEST_LIST", "COMMAND_LONG"} <= types, "demo telemetry.tlog: received messages too")
print(f"{N[0] - len(FAILURES)}/{N[0]} checks passed")
sys.exit(1 if FAILURES else 0)
