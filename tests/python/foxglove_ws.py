"""A Foxglove WebSocket client (the `websockets` package, written apart from the Rust crates)
against `wipcar-gateway demo --foxglove 127.0.0.1:0`: it starts the demo (paced at real time),
reads the server's address from the demo's line "wipcar-gateway: foxglove server ws://...",
connects with the protocol `foxglove.sdk.v1`, waits for the channels' advertisement,
subscribes to `/can/IMU_TILT` and `/controller`, and receives their messages while the demo
runs: each is a MessageData frame (opcode 1, subscription id, log time) whose payload is the
channel's JSON (IMU_TILT's signals, a control cycle). Then the demo must end with status 0.

usage: foxglove_ws.py GATEWAY_BINARY OUT_DIR [SECONDS]
       foxglove_ws.py --cmd COMMAND...   (any command that serves --foxglove, e.g. `run`)
"""
import asyncio
import json
import struct
import subprocess
import sys

import websockets

WANT = ("/can/IMU_TILT", "/controller")
# Messages of each channel to receive: 1 s of the run (500 Hz).
N = 500


def fail(msg):
    print(f"foxglove_ws: FAIL: {msg}")
    sys.exit(1)


async def client(url):
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:
        if ws.subprotocol != "foxglove.sdk.v1":
            fail(f"subprotocol {ws.subprotocol!r}")
        channels = {}
        info = None
        while not all(t in channels for t in WANT):
            m = json.loads(await asyncio.wait_for(ws.recv(), 10))
            if m["op"] == "serverInfo":
                info = m
            elif m["op"] == "advertise":
                for c in m["channels"]:
                    channels[c["topic"]] = c
        if info is None or info.get("name") != "wipcar-gateway":
            fail(f"serverInfo {info}")
        for t in WANT:
            c = channels[t]
            if c["encoding"] != "json" or c["schemaEncoding"] != "jsonschema":
                fail(f"{t}: {c['encoding']} / {c['schemaEncoding']}")
        subs = {i + 1: t for i, t in enumerate(WANT)}
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": i, "channelId": channels[t]["id"]} for i, t in subs.items()]}))
        got = {t: [] for t in WANT}
        while min(len(v) for v in got.values()) < N:
            m = await asyncio.wait_for(ws.recv(), 10)
            if isinstance(m, str):
                continue
            if m[0] != 1:
                continue
            sub, log_time = struct.unpack_from("<IQ", m, 1)
            got[subs[sub]].append((log_time, json.loads(m[13:])))
        tilt = got["/can/IMU_TILT"][-1][1]
        if not isinstance(tilt.get("TILT"), (int, float)):
            fail(f"/can/IMU_TILT payload {tilt}")
        ctl = got["/controller"][-1][1]
        if "torque_limited_left" not in ctl or "state" not in ctl:
            fail(f"/controller payload {ctl}")
        times = [t for t, _ in got["/controller"]]
        if times != sorted(times) or times[-1] - times[0] < 0.5e9:
            fail(f"/controller log times not one time axis: {times[0]}..{times[-1]}")
        return {t: len(v) for t, v in got.items()}


def main():
    if sys.argv[1] == "--cmd":
        cmd = sys.argv[2:]
    else:
        gw, out = sys.argv[1], sys.argv[2]
        seconds = sys.argv[3] if len(sys.argv) > 3 else "6"
        cmd = [gw, "demo", "--duration", seconds, "--foxglove", "127.0.0.1:0",
               "--mavlink", "udpout:127.0.0.1:9", "--out", out, "--log-level", "warn"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    url = None
    for line in p.stdout:
        if line.startswith("wipcar-gateway: foxglove server "):
            url = line.split()[-1]
            break
    if url is None:
        p.wait()
        fail(f"no server line ({cmd[1]} exit {p.returncode})")
    counts = asyncio.run(client(url))
    rest = p.communicate(timeout=120)[0]
    if p.returncode != 0:
        fail(f"{cmd[1]} exit {p.returncode}: {rest[-500:]}")
    print(f"foxglove_ws: ok: {url}: " + ", ".join(f"{t} {n}" for t, n in counts.items()))


if __name__ == "__main__":
    main()
