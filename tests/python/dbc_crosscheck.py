#!/usr/bin/env python3
"""Cross-check wipcar-dbc against cantools, for every message of dbc/wipcar.dbc, dbc/duo.dbc (the second vehicle: CAN FD, floats, Motorola) and the fixtures.

Drives the Rust JSON-lines codec service (dbc/examples/dbc_json.rs) and cantools side by side:
  A. the same physical values encode to the same bytes in Rust and in cantools;
  B. frames cantools encodes decode in Rust to cantools' values (and to the values encoded);
  C. random payload bytes decode to the same values in both (float bit patterns included);
  D. values just outside a signal's DBC range are refused by both, value-table entries outside
     it are accepted by both;
  E. E2E (wipcar.dbc): frames the Rust E2eSender protects carry COUNTER where cantools reads it
     and the CRC-8/SAE-J1850 that an independent bitwise implementation here computes over
     [DataID low, DataID high, bytes 1..7].
Any mismatch is printed and the script exits 1. Usage:
  dbc_crosscheck.py --bin target/debug/examples/dbc_json [--root .] [--cases 100] [--seed 1]
"""

import argparse
import json
import math
import os
import random
import struct
import subprocess
import sys

import cantools

from wipcar_e2e import crc8_sae_j1850, e2e_crc

DBCS = ["dbc/wipcar.dbc", "dbc/duo.dbc", "dbc/fixtures/motorola.dbc", "dbc/fixtures/float_signed.dbc",
        "dbc/fixtures/extended_mux.dbc"]


class Rust:
    """The Rust codec service, one request/response line at a time."""

    def __init__(self, binary):
        self.p = subprocess.Popen([binary], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                  text=True, bufsize=1)

    def call(self, **req):
        self.p.stdin.write(json.dumps(req) + "\n")
        self.p.stdin.flush()
        line = self.p.stdout.readline()
        if not line:
            raise SystemExit(f"FAIL: Rust codec service exited (request {req})")
        return json.loads(line)

    def close(self):
        self.p.stdin.close()
        if self.p.wait(timeout=30) != 0:
            raise SystemExit("FAIL: Rust codec service exited with an error")


def jnum(v):
    """A value for the Rust service: the exact bits of the double (decimal JSON floats do not
    round-trip through every JSON parser)."""
    return "b:" + struct.pack(">d", float(v)).hex().upper()


def unj(v):
    if isinstance(v, str) and v.startswith("b:"):
        return struct.unpack(">d", bytes.fromhex(v[2:]))[0]
    return v


def same(a, b):
    """Physical values agree (NaN equals NaN; relative 1e-12)."""
    if a is None or b is None:
        return a is b
    a, b = float(a), float(b)
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    if math.isinf(a) or math.isinf(b):
        return a == b
    return math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-12)


def raw_range(s):
    """Integer raw values the bits carry whose physical value is in the DBC range."""
    if s.is_signed:
        lo, hi = -(1 << (s.length - 1)), (1 << (s.length - 1)) - 1
    else:
        lo, hi = 0, (1 << s.length) - 1
    if s.minimum is not None and s.maximum is not None:
        a = (s.minimum - s.offset) / s.scale
        b = (s.maximum - s.offset) / s.scale
        a, b = min(a, b), max(a, b)
        lo = max(lo, math.ceil(a - 1e-6))
        hi = min(hi, math.floor(b + 1e-6))
    return lo, hi


def random_value(s, rng):
    if s.is_float:
        for _ in range(100):
            if s.length == 32:
                raw = struct.unpack("<f", struct.pack("<I", rng.getrandbits(32)))[0]
            else:
                raw = struct.unpack("<d", struct.pack("<Q", rng.getrandbits(64)))[0]
            if rng.random() < 0.5:
                raw = rng.uniform(-1000.0, 1000.0)
                if s.length == 32:
                    raw = struct.unpack("<f", struct.pack("<f", raw))[0]
            if not math.isfinite(raw):
                continue
            v = raw * s.scale + s.offset
            if not math.isfinite(v):
                continue
            if s.minimum is not None and not (s.minimum <= v <= s.maximum):
                continue
            return v
        return s.offset
    lo, hi = raw_range(s)
    r = rng.choice([lo, hi, rng.randint(lo, hi), rng.randint(lo, hi)])
    if s.length > 53:
        # Physical values are f64 in the Rust API: give both sides the same double, one that
        # still fits the bits after rounding to f64.
        v = float(r)
        while v > hi:
            v = math.nextafter(v, 0.0)
        return v * s.scale + s.offset
    return r * s.scale + s.offset


def active_signals(m, mux_values):
    """Signals present for the given {multiplexor name: value} selection."""
    out = []
    for s in m.signals:
        if s.multiplexer_ids is None:
            out.append(s)
        elif s.multiplexer_signal in mux_values and mux_values[s.multiplexer_signal] in s.multiplexer_ids:
            out.append(s)
    return out


def random_values(m, rng):
    mux = {}
    for s in m.signals:
        if s.is_multiplexer:
            ids = sorted({i for t in m.signals if t.multiplexer_signal == s.name
                          for i in (t.multiplexer_ids or [])})
            mux[s.name] = rng.choice(ids)
    values = {}
    for s in active_signals(m, mux):
        values[s.name] = mux[s.name] if s.name in mux else random_value(s, rng)
    return values


class Report:
    def __init__(self):
        self.failures = []
        self.checks = 0

    def check(self, ok, what):
        self.checks += 1
        if not ok:
            self.failures.append(what)
            if len(self.failures) <= 30:
                print("MISMATCH:", what, flush=True)


def crosscheck(rust, path, rng, cases, rep):
    db = cantools.database.load_file(path, strict=True)
    for m in db.messages:
        where = f"{os.path.basename(path)} {m.name}"
        for _ in range(cases):
            values = random_values(m, rng)
            # A. same bytes from the same values.
            try:
                c_bytes = m.encode(values, scaling=True, padding=False, strict=True)
            except Exception as e:  # noqa: BLE001 - reported as a mismatch
                rep.check(False, f"{where}: cantools refused {values}: {e}")
                continue
            r = rust.call(op="encode", dbc=path, message=m.name,
                          values={k: jnum(v) for k, v in values.items()})
            rep.check(r.get("ok") is True, f"{where}: Rust refused {values}: {r.get('error')}")
            if r.get("ok"):
                rep.check(bytes.fromhex(r["data"]) == c_bytes,
                          f"{where}: encode {values}: Rust {r['data']} cantools {c_bytes.hex().upper()}")
            # B. cantools' frame decodes in Rust to cantools' values and to the inputs.
            c_vals = m.decode(c_bytes, decode_choices=False)
            r = rust.call(op="decode", dbc=path, message=m.name, data=c_bytes.hex())
            rep.check(r.get("ok") is True, f"{where}: Rust cannot decode {c_bytes.hex()}: {r.get('error')}")
            if r.get("ok"):
                rv = {k: unj(v) for k, v in r["values"].items()}
                for s in m.signals:
                    cv = c_vals.get(s.name)
                    rep.check(same(rv.get(s.name), cv),
                              f"{where}.{s.name}: bytes {c_bytes.hex()}: Rust {rv.get(s.name)} cantools {cv}")
                    if s.name in values:
                        tol = abs(s.scale) * 1e-6 + abs(values[s.name]) * 1e-12
                        rep.check(abs(float(rv[s.name]) - values[s.name]) <= tol,
                                  f"{where}.{s.name}: encoded {values[s.name]} decoded {rv[s.name]}")
            # C. arbitrary payload bytes.
            data = bytes(rng.getrandbits(8) for _ in range(m.length))
            r = rust.call(op="decode", dbc=path, message=m.name, data=data.hex())
            rep.check(r.get("ok") is True, f"{where}: Rust cannot decode {data.hex()}: {r.get('error')}")
            if not r.get("ok"):
                continue
            rv = {k: unj(v) for k, v in r["values"].items()}
            try:
                c_vals = m.decode(data, decode_choices=False)
            except cantools.database.errors.DecodeError:
                # cantools refuses a multiplexor value that selects no group; Rust decodes the
                # plain signals and marks every multiplexed one inactive.
                rep.check(all(rv[s.name] is None for s in m.signals if s.multiplexer_ids),
                          f"{where}: bytes {data.hex()} select no group, Rust decoded muxed signals {rv}")
                continue
            for s in m.signals:
                rep.check(same(rv.get(s.name), c_vals.get(s.name)),
                          f"{where}.{s.name}: bytes {data.hex()}: Rust {rv.get(s.name)} cantools {c_vals.get(s.name)}")
        # D. range limits agree.
        base = random_values(m, rng)
        for s in active_signals(m, {k: v for k, v in base.items()
                                    if m.get_signal_by_name(k).is_multiplexer}):
            if s.is_multiplexer or s.minimum is None:
                continue
            choices = set((s.conversion.choices or {}).keys())
            out_hi = s.maximum + max(3 * abs(s.scale), abs(s.maximum) * 1e-6)
            out_lo = s.minimum - max(3 * abs(s.scale), abs(s.minimum) * 1e-6)
            for v in (out_hi, out_lo):
                if not s.is_float and round((v - s.offset) / s.scale) in choices:
                    continue
                vals = dict(base, **{s.name: v})
                try:
                    m.encode(vals, strict=True)
                    c_ok = True
                except Exception:  # noqa: BLE001
                    c_ok = False
                r = rust.call(op="encode", dbc=path, message=m.name,
                              values={k: jnum(x) for k, x in vals.items()})
                rep.check(not c_ok and r.get("ok") is False,
                          f"{where}.{s.name} = {v}: cantools accepted={c_ok}, Rust accepted={r.get('ok')}")
                if r.get("ok") is False:
                    rep.check(s.name in r.get("error", ""),
                              f"{where}.{s.name}: Rust's range error does not name the signal: {r}")
            for raw in sorted(choices):
                v = raw * s.scale + s.offset
                if s.minimum <= v <= s.maximum:
                    continue
                vals = dict(base, **{s.name: v})
                r = rust.call(op="encode", dbc=path, message=m.name,
                              values={k: jnum(x) for k, x in vals.items()})
                c = m.encode(vals, strict=True)
                rep.check(r.get("ok") is True and bytes.fromhex(r["data"]) == c,
                          f"{where}.{s.name}: table value {raw} outside range: Rust {r} cantools {c.hex()}")


def e2e_check(rust, path, rng, rep):
    db = cantools.database.load_file(path, strict=True)
    for m in db.messages:
        data_id = m.dbc.attributes["E2EDataID"].value
        for k in range(30):
            values = random_values(m, rng)
            r = rust.call(op="protect", dbc=path, message=m.name, counter=k,
                          values={n: jnum(v) for n, v in values.items()})
            rep.check(r.get("ok") is True, f"{m.name}: protect failed: {r}")
            if not r.get("ok"):
                continue
            data = bytes.fromhex(r["data"])
            dec = m.decode(data, decode_choices=False)
            rep.check(dec["COUNTER"] == k % 15, f"{m.name}: COUNTER {dec['COUNTER']} != {k % 15}")
            crc = e2e_crc(data_id, data)
            rep.check(dec["CHECKSUM"] == crc == data[0],
                      f"{m.name}: CHECKSUM {dec['CHECKSUM']:#04x}, byte 0 {data[0]:#04x}, expected {crc:#04x}")
            for n, v in values.items():
                if n in ("COUNTER", "CHECKSUM"):
                    continue
                s = m.get_signal_by_name(n)
                rep.check(abs(dec[n] - v) <= abs(s.scale) * 1e-6 + abs(v) * 1e-12,
                          f"{m.name}.{n}: protect changed {v} to {dec[n]}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bin", required=True, help="the dbc_json example binary")
    ap.add_argument("--root", default=".", help="repository root")
    ap.add_argument("--cases", type=int, default=100, help="random cases per message")
    ap.add_argument("--seed", type=int, default=20260101)
    a = ap.parse_args()
    os.chdir(a.root)
    # The comparator itself must see differences.
    assert not same(1.0, 1.0 + 1e-9) and not same(float("nan"), 0.0) and not same(None, 0.0)
    assert crc8_sae_j1850(b"123456789") == 0x4B, "CRC-8/SAE-J1850 check value"
    rng = random.Random(a.seed)
    rust = Rust(a.bin)
    rep = Report()
    for path in DBCS:
        before = rep.checks
        crosscheck(rust, path, rng, a.cases, rep)
        print(f"{path}: {rep.checks - before} checks", flush=True)
    before = rep.checks
    e2e_check(rust, "dbc/wipcar.dbc", rng, rep)
    print(f"E2E (wipcar.dbc): {rep.checks - before} checks", flush=True)
    rust.close()
    if rep.failures:
        print(f"FAIL: {len(rep.failures)} of {rep.checks} checks disagree (seed {a.seed})")
        sys.exit(1)
    print(f"OK: Rust wipcar-dbc and cantools {cantools.__version__} agree on {rep.checks} checks "
          f"(seed {a.seed})")


if __name__ == "__main__":
    main()
