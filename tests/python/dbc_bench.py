#!/usr/bin/env python3
"""cantools decode timing for every dbc/wipcar.dbc message, compared with the Rust criterion
medians of dbc/benches/decode.rs (decode + E2E check) from the same run.

The frames are built as the Rust bench builds them: 15 per message, consecutive COUNTER values,
correct CHECKSUM, every ranged signal at lo + (hi - lo) * (k + 0.5) / 15. cantools decodes with
decode_choices=False (numbers, as Rust returns), and does no E2E check (Rust does).
Usage: dbc_bench.py [--criterion-dir TARGET/criterion/dbc_decode_e2e] [--quick]
Prints a table and a final JSON line; exits 0 (wall-clock figures are reported, not asserted).
"""

import argparse
import json
import os
import statistics
import time

import cantools

from wipcar_e2e import e2e_crc


def frames(m):
    data_id = m.dbc.attributes["E2EDataID"].value
    out = []
    for k in range(15):
        values = {}
        for s in m.signals:
            if s.name in ("COUNTER", "CHECKSUM") or s.minimum is None:
                values[s.name] = 0
                continue
            x = s.minimum + (s.maximum - s.minimum) * (k + 0.5) / 15
            values[s.name] = round(x / s.scale) * s.scale
        values["COUNTER"] = k
        data = bytearray(m.encode(values, strict=True))
        data[0] = e2e_crc(data_id, data)
        out.append(bytes(data))
    return out


def time_per_frame(decode_all, n_frames, loops, repeats):
    """Median over `repeats` of the mean time per frame of `loops` passes."""
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        for _ in range(loops):
            decode_all()
        samples.append((time.perf_counter_ns() - t0) / (loops * n_frames))
    return statistics.median(samples)


def criterion_median(d, name):
    p = os.path.join(d, name, "new", "estimates.json")
    with open(p) as f:
        return json.load(f)["median"]["point_estimate"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dbc", default="dbc/wipcar.dbc")
    ap.add_argument("--criterion-dir", help="criterion output of the dbc_decode_e2e group")
    ap.add_argument("--quick", action="store_true", help="a few iterations only (CI check mode)")
    a = ap.parse_args()
    db = cantools.database.load_file(a.dbc, strict=True)
    # Many short samples and their median, like criterion, so that preemption on a busy
    # machine hits both sides alike.
    loops, repeats = (20, 3) if a.quick else (60, 51)
    per_msg = {}
    all_frames = []
    for m in db.messages:
        fs = frames(m)
        # Sanity: cantools reads back the counters the frames carry.
        assert [m.decode(f, decode_choices=False)["COUNTER"] for f in fs] == list(range(15))
        dec = m.decode

        def run(fs=fs, dec=dec):
            for f in fs:
                dec(f, decode_choices=False)

        per_msg[m.name] = (len(m.signals), time_per_frame(run, len(fs), loops, repeats))
        all_frames.append((m.decode, fs))

    def run_all():
        for k in range(15):
            for dec, fs in all_frames:
                dec(fs[k], decode_choices=False)

    n_all = 15 * len(all_frames)
    cantools_all = time_per_frame(run_all, n_all, max(1, loops // 8), repeats)

    rust = {}
    if a.criterion_dir:
        for name in per_msg:
            rust[name] = criterion_median(a.criterion_dir, name)
        rust["all_messages"] = criterion_median(a.criterion_dir, "all_messages") / len(per_msg)

    print(f"{'message':<16}{'signals':>8}{'cantools ns':>13}{'Rust ns':>10}{'ratio':>8}")
    for name, (nsig, c) in per_msg.items():
        r = rust.get(name)
        rs = f"{r:10.1f}{c / r:7.0f}x" if r else f"{'-':>10}{'-':>8}"
        print(f"{name:<16}{nsig:>8}{c:13.0f}{rs}")
    r = rust.get("all_messages")
    rs = f"{r:10.1f}{cantools_all / r:7.0f}x" if r else f"{'-':>10}{'-':>8}"
    print(f"{'all (in turn)':<16}{'':>8}{cantools_all:13.0f}{rs}")
    result = {"cantools_version": cantools.__version__,
              "cantools_ns_per_frame": {k: v[1] for k, v in per_msg.items()},
              "cantools_all_ns_per_frame": cantools_all}
    if rust:
        result["rust_median_ns_per_frame"] = rust
        result["ratio_all"] = cantools_all / rust["all_messages"]
        worst = max(v for k, v in rust.items())
        print(f"Rust decode+E2E median per frame: {rust['all_messages']:.1f} ns over all messages, "
              f"worst message {worst:.1f} ns (target < 100 ns): "
              f"{'met' if worst < 100 else 'NOT met'}")
        print(f"cantools / Rust (all messages): {result['ratio_all']:.0f}x (target >= 30x): "
              f"{'met' if result['ratio_all'] >= 30 else 'NOT met'}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
