#!/usr/bin/env python3
"""python-can's socketcand client against a running `wipcar-sim-ecu --bus tcp://127.0.0.1:0`.

Starts the binary, reads its `listening tcp://HOST:PORT` line, joins the bus with python-can
(interface "socketcand"), decodes 2 s of frames with cantools (every frame must decode and carry
a correct CRC-8/SAE-J1850), then commands the left motor with frames encoded by cantools and
protected here in Python (COUNTER + CRC), and checks that WHEEL_L_STATUS reports ENABLED: the
simulated ECU accepts an independent E2E implementation. Stops the binary with SIGTERM and
requires exit status 0.

Usage: sim_socketcand_client.py SIM_BINARY DBC SCENARIO
"""
import logging
import signal
import subprocess
import sys
import time

import can
import cantools

from sim_candump_decode import e2e_ok
from wipcar_e2e import e2e_crc


def protect(msg, data, counter):
    data = bytearray(data)
    data[1] = (data[1] & 0xF0) | counter
    data_id = int(msg.dbc.attributes["E2EDataID"].value)
    data[0] = e2e_crc(data_id, data)
    return bytes(data)


def main():
    sim, dbc, scenario = sys.argv[1:4]
    # python-can warns on every TCP read that ends mid-message: normal for a stream.
    logging.getLogger("can.interfaces.socketcand").setLevel(logging.ERROR)
    db = cantools.database.load_file(dbc, strict=True)
    proc = subprocess.Popen([sim, "--bus", "tcp://127.0.0.1:0", "--scenario", scenario,
                             "--duration", "60"], stdout=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline().strip()
        if not line.startswith("listening tcp://"):
            raise AssertionError(f"first line {line!r}")
        host, port = line[len("listening tcp://"):].rsplit(":", 1)
        bus = can.Bus(interface="socketcand", host=host, port=int(port), channel="can0")
        cmd = db.get_message_by_name("WHEEL_L_CMD")
        status = db.get_message_by_name("WHEEL_L_STATUS")
        seen = {}
        enabled_at = None
        counter = 0
        start = time.monotonic()
        commanding_from = start + 2.0
        while time.monotonic() - start < 6.0:
            m = bus.recv(timeout=2.0)
            if m is None:
                raise AssertionError("no frame for 2 s")
            msg = db.get_message_by_frame_id(m.arbitration_id)
            values = msg.decode(bytes(m.data), decode_choices=True)
            if not e2e_ok(msg, m.data):
                raise AssertionError(f"{msg.name}: bad CRC in {m.data.hex()}")
            seen[msg.name] = seen.get(msg.name, 0) + 1
            if msg.name == "IMU_TILT" and time.monotonic() > commanding_from:
                data = cmd.encode({"CHECKSUM": 0, "COUNTER": 0, "MODE": "TORQUE",
                                   "TORQUE_REQ": 0.0})
                bus.send(can.Message(arbitration_id=cmd.frame_id, is_extended_id=False,
                                     data=protect(cmd, data, counter)))
                counter = (counter + 1) % 15
            if msg.name == "WHEEL_L_STATUS" and str(values["MOTOR_STATE"]) == "ENABLED":
                enabled_at = time.monotonic() - start
                break
        bus.shutdown()
        print(f"sim_socketcand_client: frames {seen}; ENABLED after {enabled_at} s")
        if set(seen) != {"IMU_TILT", "IMU_YAW", "WHEEL_L_STATUS", "WHEEL_R_STATUS", "PEDALS"}:
            raise AssertionError(f"messages seen: {sorted(seen)}")
        if seen["IMU_TILT"] < 500:
            raise AssertionError(f"only {seen['IMU_TILT']} IMU_TILT frames in 2 s")
        if enabled_at is None:
            raise AssertionError("the left motor never reported ENABLED")
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            rc = proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            raise AssertionError("wipcar-sim-ecu did not exit on SIGTERM")
    rest = proc.stdout.read()
    if rc != 0 or "done t=" not in rest:
        raise AssertionError(f"exit status {rc}, output {rest!r}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
