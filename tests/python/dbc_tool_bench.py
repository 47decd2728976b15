#!/usr/bin/env python3
"""Time `wipcar-dbc decode` against `cantools decode` on a large candump -l log.

1. Writes a log of about --mb megabytes: random frames of every message of --dbc (fixed seed),
   in the candump -l form `(t) can0 ID#DATA` (`ID##0DATA` for CAN FD messages).
2. Times `wipcar-dbc decode --dbc DBC LOG` on the whole log (output to /dev/null).
3. Times `cantools decode --single-line --no-decode-choices [--no-strict] DBC` on the first
   --slice-mb megabytes only (cantools needs minutes for 100 MB), and extrapolates its
   per-frame time to the whole log; `wipcar-dbc` is timed on that slice too.
Prints frames/s of both and the ratio; with --min-ratio R exits 1 below R.
Usage: dbc_tool_bench.py --bin target/release/wipcar-dbc [--dbc FILE] [--mb 100] [--slice-mb 5]
"""

import argparse
import os
import random
import subprocess
import sys
import tempfile
import time

try:
    import cantools
except ImportError:
    sys.exit("FAIL: cantools is not installed in this python (tests/python/requirements.txt)")


def write_log(db, path, megabytes, seed):
    rng = random.Random(seed)
    msgs = db.messages
    target = int(megabytes * 1e6)
    size, frames, t = 0, 0, 1_700_000_000.0
    with open(path, "w") as f:
        while size < target:
            chunk = []
            for _ in range(10_000):
                m = msgs[rng.randrange(len(msgs))]
                ident = f"{m.frame_id:08X}" if m.is_extended_frame else f"{m.frame_id:03X}"
                sep = "##0" if (m.is_fd or m.length > 8) else "#"
                data = rng.randbytes(m.length).hex().upper()
                t += 0.0001
                chunk.append(f"({t:.6f}) can0 {ident}{sep}{data}\n")
            text = "".join(chunk)
            f.write(text)
            size += len(text)
            frames += len(chunk)
    return frames


def slice_log(src, dst, megabytes):
    """The first lines of `src` up to `megabytes`; returns their count."""
    limit, size, n = int(megabytes * 1e6), 0, 0
    with open(src) as f, open(dst, "w") as g:
        for line in f:
            if size >= limit:
                break
            g.write(line)
            size += len(line)
            n += 1
    return n


def timed(cmd, stdin_path):
    with open(stdin_path, "rb") as stdin, open(os.devnull, "wb") as out:
        t0 = time.perf_counter()
        r = subprocess.run(cmd, stdin=stdin, stdout=out, stderr=subprocess.PIPE)
        dt = time.perf_counter() - t0
    if r.returncode != 0:
        sys.exit(f"FAIL: {' '.join(cmd)} exited {r.returncode}: {r.stderr.decode()[-500:]}")
    return dt


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bin", required=True, help="the wipcar-dbc binary (a release build)")
    ap.add_argument("--dbc", default="dbc/fixtures/opendbc/vw_pq.dbc")
    ap.add_argument("--mb", type=float, default=100.0, help="size of the whole log")
    ap.add_argument("--slice-mb", type=float, default=5.0, help="what cantools decodes")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--min-ratio", type=float, default=None)
    args = ap.parse_args()

    try:
        cantools.database.load_file(args.dbc)
        strict = []
    except Exception:
        cantools.database.load_file(args.dbc, strict=False)
        strict = ["--no-strict"]  # the file has overlaps / signals past the frame
    db = cantools.database.load_file(args.dbc, strict=False)

    with tempfile.TemporaryDirectory() as tmp:
        log = os.path.join(tmp, "big.log")
        part = os.path.join(tmp, "slice.log")
        t0 = time.perf_counter()
        frames = write_log(db, log, args.mb, args.seed)
        size = os.path.getsize(log)
        print(f"log: {size / 1e6:.1f} MB, {frames} frames of {len(db.messages)} messages of "
              f"{args.dbc} (written in {time.perf_counter() - t0:.1f} s)")
        n_slice = slice_log(log, part, args.slice_mb)

        dt_w = timed([args.bin, "decode", "--dbc", args.dbc, log], os.devnull)
        dt_ws = timed([args.bin, "decode", "--dbc", args.dbc], part)
        cmd = [sys.executable, "-m", "cantools", "decode", "--single-line",
               "--no-decode-choices", *strict, args.dbc]
        dt_c = timed(cmd, part)

    w_fps, ws_fps, c_fps = frames / dt_w, n_slice / dt_ws, n_slice / dt_c
    print(f"wipcar-dbc decode: {dt_w:.2f} s for the whole log = {w_fps:,.0f} frames/s "
          f"({1e9 / w_fps:.0f} ns/frame); on the {args.slice_mb:g} MB slice {ws_fps:,.0f} frames/s")
    print(f"cantools decode:   {dt_c:.2f} s for the {args.slice_mb:g} MB slice ({n_slice} frames) "
          f"= {c_fps:,.0f} frames/s; extrapolated to the whole log: {frames / c_fps:.0f} s")
    ratio = w_fps / c_fps
    print(f"ratio: wipcar-dbc decode is {ratio:.1f}x faster than cantools decode "
          f"(whole log vs cantools' per-frame time on the slice)")
    print(f"load average: {' '.join(open('/proc/loadavg').read().split()[:3])} on {os.cpu_count()} cores")
    if args.min_ratio is not None and ratio < args.min_ratio:
        sys.exit(f"FAIL: ratio {ratio:.1f} < {args.min_ratio}")


if __name__ == "__main__":
    main()
