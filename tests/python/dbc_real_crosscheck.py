#!/usr/bin/env python3
"""Cross-check `wipcar-dbc check` and `wipcar-dbc decode` against cantools on real vehicles' DBCs.

For every DBC file given:
  1. cantools loads it non-strictly (as it loads DBCs with overlapping signals or signals past
     the frame) and `wipcar-dbc check FILE` must exit 0 listing the same number of messages;
  2. random frames of every message (fixed seed): random payload bytes, and for multiplexed
     messages also frames cantools encodes from random raw values with a valid multiplexor
     value (so every branch is reached), a short frame and a frame of an id the DBC lacks, are
     written to a candump -l log (classic `ID#DATA`, CAN FD `ID##<flags><DATA>`);
  3. `wipcar-dbc decode --dbc FILE LOG` and cantools' decode_message(decode_choices=False)
     decode every frame; they must agree frame by frame: the same message name (null for an
     unknown id), the same set of signals, the same values (relative tolerance 1e-9; cantools'
     NaN and infinities are JSON null), and an "error" exactly where cantools raises.
Any disagreement is printed and the script exits 1. cantools missing is a failure, not a skip.
Usage: dbc_real_crosscheck.py --bin target/debug/wipcar-dbc [--frames 20] [--seed 1] FILE...
"""

import argparse
import json
import math
import os
import random
import subprocess
import sys
import tempfile

try:
    import cantools
except ImportError:
    sys.exit("FAIL: cantools is not installed in this python (tests/python/requirements.txt)")

REL_TOL = 1e-9


def cantools_decode(db, frame_id, data):
    """(name or None, dict or None, error or None) as cantools decodes the frame."""
    try:
        msg = db.get_message_by_frame_id(frame_id)
    except KeyError:
        return None, None, None
    try:
        return msg.name, msg.decode(data, decode_choices=False), None
    except Exception as e:  # cantools raises DecodeError, bitstruct errors, ValueError ...
        return msg.name, None, f"{type(e).__name__}: {e}"


def mux_frames(msg, rng, n):
    """Frames cantools encodes from random raw values, one valid multiplexor value each."""
    out = []
    for _ in range(n):
        raw = {}
        for s in msg.signals:
            if s.is_float:
                raw[s.name] = rng.uniform(-1e6, 1e6)
            elif s.is_signed:
                raw[s.name] = rng.randrange(-(1 << (s.length - 1)), 1 << (s.length - 1))
            else:
                raw[s.name] = rng.randrange(0, 1 << s.length)
        for s in msg.signals:
            if s.is_multiplexer:
                ids = sorted({i for c in msg.signals if c.multiplexer_signal == s.name
                              for i in (c.multiplexer_ids or [])})
                if ids:
                    raw[s.name] = rng.choice(ids)
        try:
            out.append(bytes(msg.encode(raw, scaling=False, strict=False, padding=False)))
        except Exception:
            # cantools cannot pack this layout (overlaps): random bytes stand in.
            out.append(bytes(rng.randrange(256) for _ in range(msg.length)))
    return out


def frames_of(db, rng, per_message):
    """(frame_id, is_extended, is_fd, data) for every message, and two odd frames."""
    frames = []
    for msg in db.messages:
        datas = [bytes(rng.randrange(256) for _ in range(msg.length)) for _ in range(per_message)]
        if msg.is_multiplexed():
            datas += mux_frames(msg, rng, per_message)
        if msg.length > 0:
            datas.append(bytes(rng.randrange(256) for _ in range(msg.length - 1)))
        for d in datas:
            fd = msg.is_fd or len(d) > 8
            frames.append((msg.frame_id, msg.is_extended_frame, fd, d))
    ids = {(m.frame_id, m.is_extended_frame) for m in db.messages}
    unknown = next(i for i in range(0x7FF, 0, -1) if (i, False) not in ids)
    frames.append((unknown, False, False, b"\x01\x02"))
    rng.shuffle(frames)
    return frames


def candump_line(t, frame_id, ext, fd, data):
    ident = f"{frame_id:08X}" if ext else f"{frame_id:03X}"
    sep = "##0" if fd else "#"
    return f"({t:.6f}) can0 {ident}{sep}{data.hex().upper()}\n"


def close(a, b):
    if a is None or b is None:
        return a is None and b is None
    return math.isclose(float(a), float(b), rel_tol=REL_TOL, abs_tol=1e-12)


def check_file(binary, path, per_message, seed):
    db = cantools.database.load_file(path, strict=False)
    chk = subprocess.run([binary, "check", path], capture_output=True, text=True)
    if chk.returncode != 0:
        return [f"wipcar-dbc check exits {chk.returncode}: {chk.stderr.strip()}"], 0
    first = chk.stdout.splitlines()[0]
    want = f": loads: {len(db.messages)} messages,"
    problems = [] if want in first else [f"check says {first!r}, cantools has {len(db.messages)} messages"]
    rng = random.Random(f"{seed}:{os.path.basename(path)}")
    frames = frames_of(db, rng, per_message)
    with tempfile.NamedTemporaryFile("w", suffix=".log", delete=False) as log:
        for k, (fid, ext, fd, data) in enumerate(frames):
            log.write(candump_line(1.0 + k * 1e-3, fid, ext, fd, data))
        log_path = log.name
    try:
        dec = subprocess.run([binary, "decode", "--dbc", path, log_path], capture_output=True,
                             text=True)
    finally:
        os.unlink(log_path)
    if dec.returncode != 0:
        return problems + [f"wipcar-dbc decode exits {dec.returncode}: {dec.stderr.strip()}"], 0
    lines = dec.stdout.splitlines()
    if len(lines) != len(frames):
        return problems + [f"{len(lines)} JSON lines for {len(frames)} frames"], 0
    stats = {"decoded": 0, "errors": 0, "fd": sum(1 for f in frames if f[2]), "values": 0}
    for k, ((fid, ext, fd, data), line) in enumerate(zip(frames, lines)):
        got = json.loads(line)
        name, values, error = cantools_decode(db, fid, data)
        where = f"frame {k} id 0x{fid:X} data {data.hex()}"
        if got["id"] != fid or got["bus"] != "can0":
            problems.append(f"{where}: id/bus {got['id']}/{got['bus']}")
        if got["message"] != name:
            problems.append(f"{where}: message {got['message']} vs cantools {name}")
            continue
        if error is not None or "error" in got:
            if error is None or "error" not in got:
                problems.append(f"{where}: wipcar error {got.get('error')!r}, cantools {error!r}")
            stats["errors"] += 1
            continue
        if values is None:
            if got["signals"]:
                problems.append(f"{where}: signals for an unknown id")
            continue
        if set(got["signals"]) != set(values):
            problems.append(f"{where}: signals {sorted(got['signals'])} vs cantools {sorted(values)}")
            continue
        stats["decoded"] += 1
        stats["values"] += len(values)
        for sig, v in values.items():
            v = float(v)
            want_v = None if math.isnan(v) or math.isinf(v) else v
            if not close(got["signals"][sig], want_v):
                problems.append(f"{where}: {sig} = {got['signals'][sig]} vs cantools {v}")
    if stats["decoded"] == 0:
        problems.append("no frame decoded: the comparison would be empty")
    print(f"  {stats['decoded']} frames decoded ({stats['values']} values, {stats['fd']} CAN FD "
          f"frames), {stats['errors']} decode errors in both")
    return problems, len(frames)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bin", required=True, help="the wipcar-dbc binary")
    ap.add_argument("--frames", type=int, default=20, help="random frames per message")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("files", nargs="+")
    args = ap.parse_args()
    total, failed = 0, False
    for path in args.files:
        problems, n = check_file(args.bin, path, args.frames, args.seed)
        total += n
        status = "ok" if not problems else f"FAIL ({len(problems)} problems)"
        print(f"{os.path.basename(path)}: {n} frames, {status}")
        for p in problems[:10]:
            print(f"  {p}")
        failed |= bool(problems)
    if failed:
        sys.exit("FAIL: wipcar-dbc and cantools disagree")
    print(f"dbc_real_crosscheck: {len(args.files)} files, {total} frames, every frame agrees")


if __name__ == "__main__":
    main()
