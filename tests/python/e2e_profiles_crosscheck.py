"""Cross-check wipcar-dbc's E2E profiles against two implementations written apart from it.

Drives the Rust JSON-lines codec service (dbc/examples/dbc_json.rs, ops `protect_raw` and
`verify`) on dbc/fixtures/e2e_profiles.dbc's messages, random frames, counters and Data IDs:
  A. AUTOSAR Profile 1, variants 1A / 1B / 1C (DataIDMode BOTH / ALT / NIBBLE), with the header
     at byte 0 and at byte 3: the protected frame equals autosar-e2e's `e2e_p01_protect` at
     that offset, byte for byte.
  B. AUTOSAR Profile 5, header at byte 0 and at byte 2: equals autosar-e2e's
     `e2e_p05_protect`; at byte 0 the CRC also equals cantools'
     `autosar.end_to_end.compute_profile5_crc`, and cantools decodes COUNTER and CHECKSUM as
     the frame carries them.
  C. The receiver's layout accepts every frame autosar-e2e protected and refuses it with one
     random bit flipped.
Exit status 1 on any mismatch.

usage: e2e_profiles_crosscheck.py --bin target/debug/examples/dbc_json [--cases 300] [--seed 1]
"""

import argparse
import random
import sys

import cantools
import e2e.p01
import e2e.p05
from cantools.autosar.end_to_end import compute_profile5_crc

from dbc_crosscheck import Report, Rust

DBC = "dbc/fixtures/e2e_profiles.dbc"
P01_MODES = {
    "p01a": e2e.p01.E2E_P01_DATAID_BOTH,
    "p01b": e2e.p01.E2E_P01_DATAID_ALT,
    "p01c": e2e.p01.E2E_P01_DATAID_NIBBLE,
}
# (message, byte offset of its E2E header) in the fixture.
P01_MESSAGES = [("P01_HEAD", 0), ("P01_MID", 3)]
P05_MESSAGES = [("P05_HEAD", 0), ("P05_MID", 2)]


def reference(profile, data, data_id, offset, counter):
    """The frame autosar-e2e protects: the counter written where the profile puts it, then its
    protect function at `offset` (which also writes 1C's Data ID nibble)."""
    d = bytearray(data)
    if profile == "p05":
        d[offset + 2] = counter
        e2e.p05.e2e_p05_protect(d, data_id, offset=offset, increment_counter=False)
    else:
        d[offset + 1] = (d[offset + 1] & 0xF0) | counter
        e2e.p01.e2e_p01_protect(d, data_id, data_id_mode=P01_MODES[profile], offset=offset,
                                increment_counter=False)
    return bytes(d)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bin", required=True, help="the dbc_json example binary")
    ap.add_argument("--cases", type=int, default=300, help="random cases per profile and message")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    rng = random.Random(a.seed)
    db = cantools.database.load_file(DBC, strict=True)
    rust = Rust(a.bin)
    rep = Report()
    cases = [(p, m, off) for p in P01_MODES for m, off in P01_MESSAGES]
    cases += [("p05", m, off) for m, off in P05_MESSAGES]
    for profile, message, offset in cases:
        for _ in range(a.cases):
            data = bytes(rng.randrange(256) for _ in range(8))
            counter = rng.randrange(256) if profile == "p05" else rng.randrange(15)
            data_id = rng.randrange(0x1000 if profile == "p01c" else 0x10000)
            want = reference(profile, data, data_id, offset, counter)
            where = f"{profile} {message} data {data.hex()} counter {counter} data_id {data_id:#06x}"
            r = rust.call(op="protect_raw", dbc=DBC, message=message, data=data.hex(),
                          counter=counter, profile=profile, data_id=data_id)
            rep.check(r.get("ok") is True and bytes.fromhex(r.get("data", "")) == want,
                      f"{where}: Rust {r}, autosar-e2e {want.hex().upper()}")
            if profile == "p05" and offset == 0:
                crc = compute_profile5_crc(want, data_id)
                rep.check(crc == want[0] | want[1] << 8,
                          f"{where}: cantools CRC {crc:#06x}, frame {want[:2].hex()}")
                dec = db.get_message_by_name(message).decode(want, decode_choices=False)
                rep.check(dec["CHECKSUM"] == crc and dec["COUNTER"] == counter,
                          f"{where}: cantools decodes {dec}")
            v = rust.call(op="verify", dbc=DBC, message=message, data=want.hex(),
                          profile=profile, data_id=data_id)
            rep.check(v.get("valid") is True, f"{where}: a frame autosar-e2e protected refused: {v}")
            bit = rng.randrange(64)
            flipped = bytearray(want)
            flipped[bit // 8] ^= 1 << (bit % 8)
            v = rust.call(op="verify", dbc=DBC, message=message, data=flipped.hex(),
                          profile=profile, data_id=data_id)
            rep.check(v.get("valid") is False, f"{where}: bit {bit} flipped and accepted: {v}")
    rust.close()
    if rep.failures:
        print(f"e2e_profiles_crosscheck: FAIL: {len(rep.failures)} of {rep.checks} checks")
        sys.exit(1)
    print(f"e2e_profiles_crosscheck: ok: {rep.checks} checks, {len(cases)} profile/layout pairs x "
          f"{a.cases} random frames against autosar-e2e (and cantools for Profile 5)")


if __name__ == "__main__":
    main()
