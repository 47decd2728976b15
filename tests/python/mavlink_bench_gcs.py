#!/usr/bin/env python3
"""A pymavlink ground station for bench/mavlink.sh: connects to UDP_ADDR (the vehicle's udpin),
sends GCS heartbeats at 1 Hz, asks for ATTITUDE at 50 Hz (MAV_CMD_SET_MESSAGE_INTERVAL), leaves
every other stream at its default rate and reads everything for SECONDS. Prints one JSON line
with the message rates it measured. UDP_ADDR "listen": bind an ephemeral port, print
{"port": N}, and wait for the vehicle to send there (udpout).
Usage: mavlink_bench_gcs.py UDP_ADDR|listen SECONDS"""
import json
import os
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

addr, seconds = sys.argv[1], float(sys.argv[2])
if addr == "listen":  # bind an ephemeral port, print it, wait for the vehicle's udpout
    m = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190)
    print(json.dumps({"port": m.port.getsockname()[1]}), flush=True)
    if m.recv_match(type="HEARTBEAT", blocking=True, timeout=60) is None:
        sys.exit("bench GCS: no heartbeat from the vehicle")
else:
    m = mavutil.mavlink_connection("udpout:" + addr, source_system=255, source_component=190)
m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
ack = None
end = time.time() + 5
while ack is None and time.time() < end:
    m.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 30, 20000, 0, 0, 0, 0, 0)
    ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
if ack is None or ack.result != 0:
    sys.exit(f"bench GCS: SET_MESSAGE_INTERVAL not accepted ({ack})")
counts = {}
start = time.time()
last_hb = start
while time.time() - start < seconds:
    msg = m.recv_match(blocking=True, timeout=0.2)
    if msg is not None:
        counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1
    if time.time() - last_hb >= 1.0:
        last_hb = time.time()
        m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
el = time.time() - start
print(json.dumps({"seconds": el, "rates_hz": {k: round(v / el, 2) for k, v in sorted(counts.items())},
                  "total_hz": round(sum(counts.values()) / el, 1)}))
