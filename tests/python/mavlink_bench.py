#!/usr/bin/env python3
"""bench/mavlink.sh's driver: the effect of MAVLink telemetry on a control-loop-like timing probe,
and encode/parse speed against pymavlink.

The probe is the fake-vehicle harness's 500 Hz thread (absolute-deadline sleep, ~20 µs of work,
commands drained with try_recv, snapshot published to the telemetry tap each cycle). Rounds
alternate between the loop alone (--no-telemetry) and the loop with the MAVLink service at its
default streams plus a pymavlink GCS that asks for ATTITUDE at 50 Hz (mavlink_bench_gcs.py).
Figures per mode are the median over rounds of each round's p50 / p99 / max.
With GATEWAY, the real loop too: `wipcar-gateway demo` in real time with its MAVLink service at
the default streams and nobody listening, against the same with the 50 Hz-ATTITUDE GCS; the
demo's own summary.json gives the IMU-frame-to-last-torque-frame latency p99.
Usage: mavlink_bench.py HARNESS SECONDS ROUNDS [GATEWAY]"""
import json
import os
import statistics
import subprocess
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import common as mav2  # noqa: E402

harness, secs, rounds = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
gateway = sys.argv[4] if len(sys.argv) > 4 else None
here = os.path.dirname(os.path.abspath(__file__))


def last_json(text):
    return json.loads([l for l in text.splitlines() if l.startswith("{")][-1])


def baseline():
    out = subprocess.run([harness, "--no-telemetry", "--duration", str(secs)], capture_output=True,
                         text=True, timeout=secs + 60, check=True)
    return last_json(out.stdout), None


def with_telemetry():
    p = subprocess.Popen([harness, "--mavlink", "udpin:127.0.0.1:0", "--duration", str(secs + 1.5)],
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    ready = json.loads(p.stdout.readline())
    addr = ready["links"][0]["local"]
    gcs = subprocess.run([sys.executable, os.path.join(here, "mavlink_bench_gcs.py"), addr, str(secs)],
                         capture_output=True, text=True, timeout=secs + 60)
    out, _ = p.communicate(timeout=secs + 60)
    if gcs.returncode != 0:
        sys.exit("bench GCS failed: " + gcs.stderr + gcs.stdout)
    return last_json(out), json.loads(gcs.stdout.strip().splitlines()[-1])


runs = {"alone": [], "telemetry": []}
gcs_rates = []
for r in range(rounds):
    for mode, fn in (("alone", baseline), ("telemetry", with_telemetry)):
        rep, g = fn()
        runs[mode].append(rep)
        if g:
            gcs_rates.append(g)
        print(f"round {r + 1} {mode:9s}: wake late p50 {rep['wake_late_us']['p50']:7.1f} us  "
              f"p99 {rep['wake_late_us']['p99']:8.1f} us  cycle p99 {rep['cycle_us']['p99']:6.1f} us  "
              f"overruns {rep['overruns']}/{rep['cycles']}", flush=True)


def med(mode, block, key):
    return statistics.median(r[block][key] for r in runs[mode])


print()
print(f"== control-loop probe, 500 Hz, {rounds} rounds x {secs:.0f} s per mode (median of per-round figures)")
print(f"{'':28s}{'alone':>12s}{'telemetry':>12s}{'ratio':>8s}")
rows = [("wake-up lateness p50 [us]", "wake_late_us", "p50"), ("wake-up lateness p99 [us]", "wake_late_us", "p99"),
        ("cycle time p50 [us]", "cycle_us", "p50"), ("cycle time p99 [us]", "cycle_us", "p99"),
        ("cycle time max [us]", "cycle_us", "max")]
for label, block, key in rows:
    a, t = med("alone", block, key), med("telemetry", block, key)
    print(f"{label:28s}{a:12.1f}{t:12.1f}{t / a if a else float('nan'):8.2f}")
lat_a = med("alone", "wake_late_us", "p99") + med("alone", "cycle_us", "p99")
lat_t = med("telemetry", "wake_late_us", "p99") + med("telemetry", "cycle_us", "p99")
ov = [100.0 * sum(r["overruns"] for r in runs[m]) / max(1, sum(r["cycles"] for r in runs[m]))
      for m in ("alone", "telemetry")]
print(f"{'overruns [% of cycles]':28s}{ov[0]:12.2f}{ov[1]:12.2f}")
mv = runs["telemetry"][-1]["mavlink"]
print(f"MAVLink: {mv['tx_frames']} frames sent in the last round, {mv['tx_dropped']} dropped, "
      f"tap published {mv['tap_published']} skipped {mv['tap_skipped']}")
if gcs_rates:
    g = gcs_rates[-1]
    print(f"GCS measured: ATTITUDE {g['rates_hz'].get('ATTITUDE', 0)} Hz, total {g['total_hz']} msg/s")
verdict = "within" if lat_t <= 1.10 * lat_a else "NOT within"
print(f"latency p99 (wake-up lateness + cycle) {lat_a:.1f} us alone, {lat_t:.1f} us with telemetry: "
      f"ratio {lat_t / lat_a:.2f}, {verdict} the 10 % target")

print()
print("== encode / parse one ATTITUDE frame: Rust (this crate) vs pymavlink, same run")
n = 200000
rust = json.loads(subprocess.run([harness, "--encode-bench", str(n)], capture_output=True, text=True,
                                 check=True).stdout.strip())
m = mav2.MAVLink(None, srcSystem=1, srcComponent=1)
msg = mav2.MAVLink_attitude_message(1234, 0.01, -0.02, 1.5, 0.0, 0.1, -0.2)
k = 20000
t0 = time.perf_counter()
bufs = [msg.pack(m) for _ in range(k)]
py_enc = (time.perf_counter() - t0) * 1e9 / k
blob = b"".join(bufs)
rx = mav2.MAVLink(None)
t0 = time.perf_counter()
parsed = rx.parse_buffer(blob)
py_dec = (time.perf_counter() - t0) * 1e9 / k
ms = mav2.MAVLink(None, srcSystem=1, srcComponent=1)
ms.signing.secret_key = bytes(32 * [5])
ms.signing.sign_outgoing = True
t0 = time.perf_counter()
for _ in range(k):
    msg.pack(ms)
py_sig = (time.perf_counter() - t0) * 1e9 / k
assert len(parsed) == k, len(parsed)
print(f"{'':22s}{'Rust ns':>10s}{'pymavlink ns':>14s}{'speed-up':>10s}")
for label, r_ns, p_ns in (("encode", rust["unsigned"]["encode_ns"], py_enc),
                          ("encode + sign", rust["signed"]["encode_ns"], py_sig),
                          ("parse + decode", rust["unsigned"]["parse_decode_ns"], py_dec)):
    print(f"{label:22s}{r_ns:10.0f}{p_ns:14.0f}{p_ns / r_ns:9.1f}x")

if gateway:
    import socket
    import tempfile
    print()
    print(f"== the real loop: wipcar-gateway demo, real time, {rounds} rounds x {secs:.0f} s per mode")
    res = {"no GCS": [], "GCS 50 Hz ATTITUDE": []}
    for r in range(rounds):
        for mode in res:
            with tempfile.TemporaryDirectory() as d:
                if mode == "no GCS":
                    s0 = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                    s0.bind(("127.0.0.1", 0))  # a port nobody reads: frames go nowhere
                    target = f"udpout:127.0.0.1:{s0.getsockname()[1]}"
                    subprocess.run([gateway, "demo", "--duration", str(secs), "--mavlink", target, "--out", d,
                                    "--log-level", "error"], capture_output=True, timeout=secs + 120, check=True)
                    s0.close()
                else:
                    g = subprocess.Popen([sys.executable, os.path.join(here, "mavlink_bench_gcs.py"), "listen",
                                          str(secs - 1)], stdout=subprocess.PIPE, text=True)
                    port = json.loads(g.stdout.readline())["port"]
                    p = subprocess.Popen([gateway, "demo", "--duration", str(secs), "--mavlink",
                                          f"udpout:127.0.0.1:{port}", "--out", d, "--log-level", "error"],
                                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                    gout, _ = g.communicate(timeout=secs + 120)
                    p.wait(timeout=secs + 120)
                    rates = json.loads(gout.strip().splitlines()[-1])["rates_hz"]
                    print(f"        GCS measured ATTITUDE {rates.get('ATTITUDE', 0)} Hz from the real gateway")
                summ = json.load(open(os.path.join(d, "summary.json")))["timing"]
                res[mode].append(summ)
                print(f"round {r + 1} {mode:20s}: latency p50 {summ['latency_us_p50']:7.1f} us  "
                      f"p99 {summ['latency_us_p99']:8.1f} us  jitter p99 {summ['jitter_us_p99']:8.1f} us  "
                      f"overruns {summ['overruns']}/{summ['cycles']}", flush=True)
    a = statistics.median(x["latency_us_p99"] for x in res["no GCS"])
    b = statistics.median(x["latency_us_p99"] for x in res["GCS 50 Hz ATTITUDE"])
    print(f"real loop latency p99 (median): {a:.1f} us without a GCS, {b:.1f} us with the 50 Hz GCS: "
          f"ratio {b / a:.2f}")
