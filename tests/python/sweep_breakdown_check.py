#!/usr/bin/env python3
"""Checks scripts/sweep-breakdown.py against a sweep's own summary.json: one bin over a
parameter's whole range gives every case and each controller's outside-bounds and fallen counts
as summary.json has them; four bins partition the cases; a bad parameter is a one-line error.

    python tests/python/sweep_breakdown_check.py SWEEP_DIR
"""

import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCRIPT = os.path.join(ROOT, "scripts", "sweep-breakdown.py")


def run(*args, ok=True):
    p = subprocess.run([sys.executable, SCRIPT, *args], capture_output=True, text=True)
    if ok and p.returncode != 0:
        sys.exit(f"sweep-breakdown.py {' '.join(args)} failed: {p.stderr}")
    return p


def table_rows(text, first_header):
    lines = text.splitlines()
    start = next(i for i, l in enumerate(lines) if l.startswith(f"| {first_header} |"))
    rows = []
    for l in lines[start + 2:]:
        if not l.startswith("|"):
            break
        rows.append([c.strip() for c in l.strip("|").split("|")])
    return rows


def main():
    d = sys.argv[1]
    summary = json.load(open(os.path.join(d, "summary.json")))
    n = summary["sweep"]["cases"]
    per = {c["controller"]: c for c in summary["controllers"]}
    names = summary["sweep"]["controllers"]

    rows = table_rows(run(d, "--by", "payload_mass", "--bins", "1").stdout, "payload_mass")
    assert len(rows) == 1, rows
    assert int(rows[0][1]) == n, (rows, n)
    for k, cell in zip(names, rows[0][2:]):
        out, fell = cell.replace("(", "").replace(")", "").split()
        want_out = round(100 * per[k]["outside_bounds"]["count"] / n)
        want_fell = round(100 * per[k]["fell"]["count"] / n)
        assert (int(out), int(fell)) == (want_out, want_fell), (k, cell, want_out, want_fell)

    rows = table_rows(run(d, "--by", "bus_delay_s", "--bins", "4").stdout, "bus_delay_s")
    assert len(rows) == 4 and sum(int(r[1]) for r in rows) == n, rows

    bad = run(d, "--by", "no_such_parameter", ok=False)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1, bad.stderr
    assert "no_such_parameter" in bad.stderr, bad.stderr
    print(f"sweep-breakdown.py: agrees with summary.json on {n} cases x {len(names)} controllers")


if __name__ == "__main__":
    main()
