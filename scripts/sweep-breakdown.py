#!/usr/bin/env python3
"""Where each controller of a wipcar Monte-Carlo sweep fails: outcome rates by ranges of the
drawn parameters, from the sweep's cases.csv and summary.json (`wipcar-gateway study sweep` or
`study merge` output). Standard library only.

    python scripts/sweep-breakdown.py DIR [--by PARAM]... [--bins N] [--where PARAM<VALUE]...

For each PARAM (default: every drawn distribution in summary.json) the distribution's range
[low, high] is cut into N equal bins (default 4) and a markdown table gives, per bin, the cases
and per controller the share outside the paper's bounds (fallen included) and the share fallen.
`--where` keeps only the cases whose parameter is below (`<`) or above (`>`) a value (e.g.
`--where bus_delay_s<0.002`). A last table counts, for each pair of controllers, the cases in
which one stays within the bounds and the other does not. Errors are one line and exit 2.
"""

import argparse
import csv
import json
import os
import re
import sys


def fail(msg):
    print(f"sweep-breakdown: {msg}", file=sys.stderr)
    sys.exit(2)


def load(dir_):
    summary_path = os.path.join(dir_, "summary.json")
    cases_path = os.path.join(dir_, "cases.csv")
    try:
        with open(summary_path) as f:
            summary = json.load(f)
        with open(cases_path, newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError as e:
        fail(f"{e.filename}: {e.strerror}")
    except json.JSONDecodeError as e:
        fail(f"{summary_path}: not JSON ({e})")
    try:
        sweep = summary["sweep"]
        controllers = sweep["controllers"]
        dists = {d["name"]: (float(d["low"]), float(d["high"])) for d in sweep["distributions"]}
    except (KeyError, TypeError) as e:
        fail(f"{summary_path}: not a sweep's summary.json (no {e})")
    if not rows:
        fail(f"{cases_path}: no rows")
    need = {"case", "controller", "fell", "within_bounds"}
    if not need <= set(rows[0]):
        fail(f"{cases_path}: not a sweep's cases.csv (columns {sorted(need - set(rows[0]))} missing)")
    return controllers, dists, rows


def parse_where(text, dists):
    m = re.fullmatch(r"\s*([a-z_0-9]+)\s*([<>])\s*([-+0-9.eE]+)\s*", text)
    if not m:
        fail(f"--where {text!r}: expected PARAM<VALUE or PARAM>VALUE")
    name, op, value = m.group(1), m.group(2), m.group(3)
    if name not in dists:
        fail(f"--where {text!r}: {name} is not a drawn parameter (one of {', '.join(dists)})")
    try:
        v = float(value)
    except ValueError:
        fail(f"--where {text!r}: {value!r} is not a number")
    return name, op, v


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("dir", help="a sweep's output directory (cases.csv, summary.json)")
    p.add_argument("--by", action="append", default=[], help="a drawn parameter (repeatable)")
    p.add_argument("--bins", type=int, default=4)
    p.add_argument("--where", action="append", default=[], help="PARAM<VALUE or PARAM>VALUE")
    a = p.parse_args()
    if not 1 <= a.bins <= 100:
        fail(f"--bins {a.bins}: 1 to 100")
    controllers, dists, rows = load(a.dir)
    for name in a.by:
        if name not in dists:
            fail(f"--by {name}: not a drawn parameter (one of {', '.join(dists)})")
    wheres = [parse_where(w, dists) for w in a.where]

    # One entry per case: the drawn parameters (the same on every controller's row) and each
    # controller's outcome.
    cases = {}
    for i, r in enumerate(rows, start=2):
        try:
            c = cases.setdefault(int(r["case"]), {"params": {k: float(r[k]) for k in dists}})
        except (KeyError, ValueError, TypeError) as e:
            fail(f"cases.csv line {i}: bad value or too few columns ({e})")
        c[r["controller"]] = (r["fell"] == "1", r["within_bounds"] == "1")
    for n, c in cases.items():
        missing = [k for k in controllers if k not in c]
        if missing:
            fail(f"cases.csv: case {n} has no row for {', '.join(missing)}")
    selected = [
        c for c in cases.values()
        if all((c["params"][n] < v) if op == "<" else (c["params"][n] > v) for n, op, v in wheres)
    ]
    title = f"{len(selected)} of {len(cases)} cases"
    if wheres:
        title += " with " + " and ".join(f"{n} {op} {v:g}" for n, op, v in wheres)
    print(f"# {title}\n")
    print("Each cell: outside the bounds % (fallen %).\n")

    for name in a.by or list(dists):
        low, high = dists[name]
        width = (high - low) / a.bins
        print(f"| {name} | cases | " + " | ".join(controllers) + " |")
        print("| --- | --- |" + " --- |" * len(controllers))
        for b in range(a.bins):
            lo = low + b * width
            hi = high if b == a.bins - 1 else low + (b + 1) * width
            inside = [
                c for c in selected
                if lo <= c["params"][name] < hi or (b == a.bins - 1 and c["params"][name] == hi)
            ]
            cells = []
            for k in controllers:
                if not inside:
                    cells.append("-")
                    continue
                out = sum(not c[k][1] for c in inside)
                fell = sum(c[k][0] for c in inside)
                cells.append(f"{100 * out / len(inside):.0f} ({100 * fell / len(inside):.0f})")
            print(f"| {lo:.4g}..{hi:.4g} | {len(inside)} | " + " | ".join(cells) + " |")
        print()

    print("| within the bounds | but not | cases |")
    print("| --- | --- | --- |")
    for x in controllers:
        for y in controllers:
            if x != y:
                n = sum(c[x][1] and not c[y][1] for c in selected)
                print(f"| {x} | {y} | {n} |")


if __name__ == "__main__":
    main()
