#!/usr/bin/env python3
"""Cross-check of wipcar-sim-ecu recordings with independent tools.

For each run directory given (each holds a can.log written by `wipcar-sim-ecu --fast --out DIR`,
named after its scenario): python-can's candump reader parses the whole log, cantools decodes
every frame with wipcar.dbc (strict database, any error fails), and an independent Python
CRC-8/SAE-J1850 + counter check verifies the E2E fields. Expectations per scenario (frame
counts from GenMsgCycleTime, the faults' frames) are asserted; any deviation exits non-zero.

Usage: sim_candump_decode.py DBC RUN_DIR...
"""
import collections
import os
import sys

import can
import cantools

from wipcar_e2e import e2e_crc


def e2e_ok(msg, data):
    data_id = int(msg.dbc.attributes["E2EDataID"].value)
    return e2e_crc(data_id, data) == data[0]


def check_run(db, run_dir):
    name = os.path.basename(os.path.normpath(run_dir))
    path = os.path.join(run_dir, "can.log")
    frames = list(can.CanutilsLogReader(path))
    if not frames:
        raise AssertionError(f"{path}: no frames")
    per_id = collections.defaultdict(list)
    bad_crc = collections.Counter()
    jumps = collections.Counter()
    last_counter = {}
    for f in frames:
        msg = db.get_message_by_frame_id(f.arbitration_id)  # KeyError on an unknown id
        values = msg.decode(bytes(f.data), decode_choices=True, scaling=True)
        for sig in msg.signals:
            if sig.name not in values:
                raise AssertionError(f"{path}: {msg.name} lacks {sig.name}")
        per_id[msg.name].append((f.timestamp, values))
        if not e2e_ok(msg, f.data):
            bad_crc[msg.name] += 1
        counter = f.data[1] & 0x0F
        prev = last_counter.get(msg.name)
        if prev is not None and counter != (prev + 1) % 15:
            jumps[msg.name] += 1
        last_counter[msg.name] = counter
    duration = max(f.timestamp for f in frames)
    print(f"{name}: {len(frames)} frames over {duration:.3f} s decoded by cantools; "
          f"bad CRC {dict(bad_crc)}; counter jumps {dict(jumps)}")

    def count(m):
        return len(per_id[m])

    def expected(m, missing_s=0.0):
        cycle = db.get_message_by_name(m).cycle_time / 1000.0
        return int(round((duration - missing_s) / cycle)) + 1

    vehicle = ["IMU_TILT", "IMU_YAW", "WHEEL_L_STATUS", "WHEEL_R_STATUS", "PEDALS"]
    if set(per_id) != set(vehicle):
        raise AssertionError(f"{name}: messages {sorted(per_id)}")
    silenced = {"faults-imu-silence": ["IMU_TILT", "IMU_YAW"],
                "faults-wheel-silence": ["WHEEL_L_STATUS"]}.get(name, [])
    for m in vehicle:
        if m in silenced:
            # 0.3 s of silence at 2 ms: 150 frames fewer.
            if count(m) != expected(m) - 150:
                raise AssertionError(f"{name}: {m}: {count(m)} frames, {expected(m) - 150} expected")
        elif count(m) != expected(m):
            raise AssertionError(f"{name}: {m}: {count(m)} frames, {expected(m)} expected")
    expect_bad = {"faults-bad-crc": {"IMU_TILT": 150, "IMU_YAW": 150}}.get(name, {})
    if dict(bad_crc) != expect_bad:
        raise AssertionError(f"{name}: bad CRC frames {dict(bad_crc)}, expected {expect_bad}")
    expect_jumps = {"faults-counter-jump": {"WHEEL_R_STATUS": 150},
                    "faults-imu-silence": {"IMU_TILT": 0, "IMU_YAW": 0}}.get(name, {})
    expect_jumps = {k: v for k, v in expect_jumps.items() if v}
    if dict(jumps) != expect_jumps:
        raise AssertionError(f"{name}: counter jumps {dict(jumps)}, expected {expect_jumps}")
    # Physical sanity on decoded values: the paper's initial tilt in the first IMU_TILT frame.
    t0, first_tilt = per_id["IMU_TILT"][0]
    if name == "paper" and not abs(first_tilt["TILT"] - 0.17453) < 0.05:
        raise AssertionError(f"paper: first TILT {first_tilt['TILT']}")
    if name == "faults-motor-fault":
        states = [(t, v["MOTOR_STATE"], v["FAULT_OVERCURRENT"]) for t, v in per_id["WHEEL_L_STATUS"]]
        in_window = [s for s in states if 12.0 <= s[0] < 13.0]
        if not in_window or any(str(s[1]) != "FAULT" or str(s[2]) != "FAULT" for s in in_window):
            raise AssertionError(f"{name}: WHEEL_L_STATUS not FAULT in the window: {in_window[:3]}")
    if name == "faults-stuck-imu":
        window = [v["TILT"] for t, v in per_id["IMU_TILT"] if 12.0 <= t < 13.0]
        if len(window) != 500 or len(set(window)) != 1:
            raise AssertionError(f"{name}: {len(window)} frames, {len(set(window))} distinct tilts")
    if name == "faults-frame-delay":
        times = [t for t, _ in per_id["IMU_TILT"]]
        gaps = [b - a for a, b in zip(times, times[1:])]
        if not any(g > 0.015 for g in gaps):
            raise AssertionError(f"{name}: no 20 ms hold-back visible in IMU_TILT")
    return len(frames)


def main():
    if len(sys.argv) < 3:
        print(__doc__, file=sys.stderr)
        return 2
    db = cantools.database.load_file(sys.argv[1], strict=True)
    total = 0
    for run_dir in sys.argv[2:]:
        total += check_run(db, run_dir)
    print(f"sim_candump_decode: {len(sys.argv) - 2} runs, {total} frames, all decoded and checked")
    return 0


if __name__ == "__main__":
    sys.exit(main())
