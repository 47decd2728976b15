"""A Foxglove WebSocket client (the `websockets` package, written apart from the Rust crates)
against `wipcar-gateway demo --foxglove 127.0.0.1:0`: it starts the demo (paced at real time),
reads the server's address from the demo's line "wipcar-gateway: foxglove server ws://...",
connects with the protocol `foxglove.sdk.v1`, waits for the channels' advertisement,
subscribes to `/can/IMU_TILT` and `/controller`, and receives their messages while the demo
runs: each is a MessageData frame (opcode 1, subscription id, log time) whose payload is the
channel's JSON (IMU_TILT's signals, a control cycle). Then the demo must end with status 0.

Beside it, a second client that falls behind: a 4 KiB receive buffer, subscribed to every
channel, reading nothing. The server must drop messages for it rather than wait (the first
client still gets its messages, the demo still ends with status 0) and count them: the demo's
line "wipcar-gateway: foxglove closed: N messages dropped ..." must give N > 0 (what its full
outbox shed, and what was still queued for it at the close). This relies on the host's TCP
buffers (the server's send buffer, up to net.ipv4.tcp_wmem's maximum, 4 MiB by default) holding
less than the run sends it: about 7 MB in 6 s.

usage: foxglove_ws.py GATEWAY_BINARY OUT_DIR [SECONDS]
       foxglove_ws.py --cmd COMMAND...   (any command that serves --foxglove, e.g. `run`)
"""
import asyncio
import json
import re
import socket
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
    # close_timeout: the foxglove crate's server answers the close frame but leaves the TCP
    # connection to the client, whose wait for it would otherwise be websockets' 10 s.
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None,
                                  close_timeout=1) as ws:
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


async def slow_client(url, stop):
    """Subscribes to every channel through a 4 KiB receive buffer and reads nothing until
    `stop` is set (then closes)."""
    host, port = re.match(r"ws://\[?([^\]]+)\]?:(\d+)", url).groups()
    sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.connect((host, int(port)))
    async with websockets.connect(url, sock=sock, subprotocols=["foxglove.sdk.v1"],
                                  max_size=None, max_queue=1, close_timeout=1) as ws:
        ids = []
        while not ids:
            m = json.loads(await asyncio.wait_for(ws.recv(), 10))
            if m["op"] == "advertise":
                ids = [c["id"] for c in m["channels"]]
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": i + 1, "channelId": c} for i, c in enumerate(ids)]}))
        # The socket is no longer read: websockets' own queue holds one message (max_queue).
        sock_reader = ws.transport
        sock_reader.pause_reading()
        await stop.wait()
        sock_reader.resume_reading()
    return len(ids)


async def both(url):
    stop = asyncio.Event()
    slow = asyncio.create_task(slow_client(url, stop))
    counts = await client(url)
    return counts, stop, slow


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

    async def run():
        counts, stop, slow = await both(url)
        # The slow client holds on, unread, until the run has ended.
        loop = asyncio.get_running_loop()
        rest = await loop.run_in_executor(None, lambda: p.communicate(timeout=120)[0])
        stop.set()
        try:
            n_channels = await slow
        except websockets.exceptions.ConnectionClosed:
            n_channels = None  # the server closed it at the run's end: as expected
        return counts, rest, n_channels

    counts, rest, n_channels = asyncio.run(run())
    if p.returncode != 0:
        fail(f"{cmd[1]} exit {p.returncode}: {rest[-500:]}")
    m = re.search(r"^wipcar-gateway: foxglove closed: (\d+) messages dropped", rest, re.M)
    if m is None:
        fail(f"no closing line with the dropped count in {rest[-500:]!r}")
    dropped = int(m.group(1))
    if dropped == 0:
        fail("the client that read nothing lost nothing: the server must have waited for it")
    print(f"foxglove_ws: ok: {url}: " + ", ".join(f"{t} {n}" for t, n in counts.items())
          + f"; the client that fell behind: {dropped} messages dropped, counted")


if __name__ == "__main__":
    main()
