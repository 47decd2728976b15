"""Checks a demo run of the second vehicle (dbc/duo.dbc, config/duo.toml) with tools written apart
from the Rust crates: the paper's bounds in summary.json; every frame of can.log (classic and CAN
FD lines) decoded by cantools with duo.dbc (strict), FD frames on FD messages of their length;
every E2E-protected frame's CRC recomputed with autosar-e2e (Profiles 1A, 1C and 5); one
DRIVE_CMD per control cycle, carrying both wheels' torques.

Usage: duo_check.py RUN_DIR
"""

import json
import pathlib
import sys

import cantools

sys.path.insert(0, str(pathlib.Path(__file__).parent))
from e2e_profiles_crosscheck import reference  # noqa: E402  (autosar-e2e's protect)

# The E2E profile and Data ID of each protected message (duo.dbc's E2EProfile / E2EDataID).
PROFILES = {"VCU_STATUS": "p01a", "PEDAL_BOX": "p01a", "DRIVE_CMD": "p01c",
            "AHRS_ATTITUDE": "p05", "DRIVE_STATUS": "p05"}


def main():
    d = pathlib.Path(sys.argv[1])
    s = json.loads((d / "summary.json").read_text())
    m, b = s["metrics"], s["bus"]
    assert s["fell"] is False and s["faults"] == [] and s["final_state"] == "armed", s
    assert m["heading_rms_error_rad"] < 0.05 and m["tilt_max_abs_rad"] < 0.05, m
    assert b["e2e_errors"] == 0 and b["decode_errors"] == 0 and b["timeouts"] == 0, b
    db = cantools.database.load_file("dbc/duo.dbc", strict=True)
    counts, fd, crcs, differ = {}, 0, 0, 0
    for line in (d / "can.log").read_text().splitlines():
        _, _, fr = line.split()
        ident, data = fr.split("#", 1)
        is_fd = data.startswith("#")
        if is_fd:
            data = data[2:]   # "#" and the flags digit
        ident, data = int(ident, 16), bytes.fromhex(data)
        msg = db.get_message_by_frame_id(ident)
        assert msg.is_fd == is_fd and msg.length == len(data), (line, msg.is_fd, msg.length)
        fd += is_fd
        sig = msg.decode(data, decode_choices=False)
        counts[msg.name] = counts.get(msg.name, 0) + 1
        profile = PROFILES.get(msg.name)
        if profile:
            data_id = msg.dbc.attributes["E2EDataID"].value
            counter = data[2] if profile == "p05" else data[1] & 0x0F
            assert reference(profile, data, data_id, 0, counter) == data, (line, profile)
            crcs += 1
        if msg.name == "DRIVE_CMD" and abs(sig["TORQUE_LEFT"] - sig["TORQUE_RIGHT"]) > 0.05:
            differ += 1
    cycles = s["timing"]["cycles"]
    assert counts["DRIVE_CMD"] == cycles + 1, (counts, cycles)   # + the shutdown's
    assert differ > 1000, differ   # the heading manoeuvre: both torques, each its own
    assert sum(counts.values()) == b["frames_rx"] + b["frames_tx"], (counts, b)
    print(f"duo: heading RMS {m['heading_rms_error_rad']:.4f} rad, max |tilt| {m['tilt_max_abs_rad']:.5f} rad; "
          f"{sum(counts.values())} frames decoded by cantools ({fd} CAN FD), {crcs} E2E CRCs checked by "
          f"autosar-e2e, {counts['DRIVE_CMD']} DRIVE_CMD for {cycles} cycles")


if __name__ == "__main__":
    main()
