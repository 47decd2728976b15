"""python-can's socketcand client against wipcar-drivers' socketcand server.

Usage: python drivers_socketcand.py SERVER_BINARY DBC_FILE REPLAY_BINARY CANDUMP_FIXTURE

Starts the server (example `socketcand_server`: 127.0.0.1, port 0, with the in-process
responder and a candump log), reads the port it reports, then checks with two python-can
`socketcand` buses:
  * frames sent by one client reach the other unchanged (standard, extended, 0..8 bytes),
    and never come back to the sender;
  * the Rust responder on the in-process bus answers each request frame (both directions
    through the server, ordered);
  * 2,000 frames in a burst arrive complete and in order;
  * 1,000 idle TCP clients (connect, never read or write) do not lock python-can out: a third
    python-can bus still joins and exchanges frames with the first two, which keep their place;
  * the `candump_replay` example replays a can-utils candump file onto the server over
    tcp:// (Bus::open + Replayer in another process) and python-can receives its frames;
  * the server's candump log is accepted by cantools' `decode` and decodes a DBC message
    encoded here by cantools to the same values;
  * every line of that log is read by can-utils' log2long (the frame parser canplayer uses).
Prints "N passed, N failed" and exits non-zero on any failure.
"""

import logging
import os
import resource
import socket
import subprocess
import sys
import tempfile
import time

import can
import cantools

RECV_TIMEOUT = 10.0
# python-can warns on every TCP read that ends mid-message; that is normal streaming.
logging.getLogger("can").setLevel(logging.ERROR)
results = {"passed": 0, "failed": 0}


def check(name, fn):
    try:
        fn()
    except Exception as exc:  # noqa: BLE001 - report every failure, keep going
        results["failed"] += 1
        print(f"FAIL {name}: {type(exc).__name__}: {exc}", flush=True)
    else:
        results["passed"] += 1
        print(f"ok   {name}", flush=True)


def recv(bus, what):
    msg = bus.recv(timeout=RECV_TIMEOUT)
    if msg is None:
        raise AssertionError(f"no frame within {RECV_TIMEOUT} s while waiting for {what}")
    return msg


def same_frame(got, want):
    assert got.arbitration_id == want.arbitration_id, (hex(got.arbitration_id), hex(want.arbitration_id))
    assert got.is_extended_id == want.is_extended_id, (got, want)
    assert bytes(got.data) == bytes(want.data), (bytes(got.data).hex(), bytes(want.data).hex())


def main():
    server_bin, dbc_path, replay_bin, fixture = sys.argv[1:5]
    tmp = tempfile.mkdtemp(prefix="wipcar-socketcand-")
    log_path = os.path.join(tmp, "bus.log")
    # The server runs with 256 file descriptors: were it to keep every one of the 1,000 idle
    # clients below, it would run out and stop accepting (it keeps at most 64).
    server = subprocess.Popen(
        [server_bin, "--listen", "127.0.0.1:0", "--bus", "can0", "--responder", "--log", log_path],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: resource.setrlimit(
            resource.RLIMIT_NOFILE, (256, resource.getrlimit(resource.RLIMIT_NOFILE)[1])),
    )
    line = server.stdout.readline().strip()
    if not line.startswith("listening "):
        print(f"FAIL server did not report its address, said {line!r}")
        server.kill()
        sys.exit(1)
    host, port = line.split()[1].rsplit(":", 1)
    port = int(port)
    print(f"server at {host}:{port}", flush=True)
    a = can.Bus(interface="socketcand", channel="can0", host=host, port=port)
    b = can.Bus(interface="socketcand", channel="can0", host=host, port=port)
    db = cantools.database.load_file(dbc_path, strict=True)
    pedals_values = None

    def a_to_b():
        frames = [
            can.Message(arbitration_id=0x123, data=bytes([0x11, 0x22, 0x33, 0x44]), is_extended_id=False),
            can.Message(arbitration_id=0x1ABCDEF0, data=bytes(range(8)), is_extended_id=True),
            can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False),
            can.Message(arbitration_id=0x000, data=bytes([0xFF]), is_extended_id=False),
        ]
        for f in frames:
            a.send(f)
        for f in frames:
            same_frame(recv(b, hex(f.arbitration_id)), f)
        # B talks back; A must see B's frame and none of its own
        back = can.Message(arbitration_id=0x321, data=b"\x01\x02", is_extended_id=False)
        b.send(back)
        same_frame(recv(a, "B's answer"), back)

    def rust_responder_answers():
        for i in range(16):
            req = can.Message(arbitration_id=0x600 + i, data=bytes([i, 0x0F, 0xF0, 0x55][: 1 + i % 4]), is_extended_id=False)
            a.send(req)
            got = recv(a, f"answer to {req.arbitration_id:#x}")
            assert got.arbitration_id == req.arbitration_id + 0x100, hex(got.arbitration_id)
            assert bytes(got.data) == bytes(x ^ 0xFF for x in req.data), bytes(got.data).hex()
            # B sees request and answer, in bus order
            assert recv(b, "request").arbitration_id == req.arbitration_id
            assert recv(b, "answer").arbitration_id == req.arbitration_id + 0x100

    def burst_2000_in_order():
        n = 2000
        for i in range(n):
            a.send(can.Message(arbitration_id=0x400 + (i % 0x100), data=i.to_bytes(4, "little"), is_extended_id=False))
        for i in range(n):
            got = recv(b, f"burst frame {i}")
            assert int.from_bytes(got.data, "little") == i, (i, bytes(got.data).hex())
            assert got.arbitration_id == 0x400 + (i % 0x100)

    def dbc_frame_through_bus():
        nonlocal pedals_values
        msg = db.get_message_by_name("PEDALS")
        values = {s.name: 0 for s in msg.signals}
        values.update({"ACCEL_PEDAL": 0.25, "DECEL_PEDAL": 0.5, "SEAT_POS": -0.01, "SW_SEAT_OCCUPIED": 1})
        data = msg.encode(values, strict=False)
        a.send(can.Message(arbitration_id=msg.frame_id, data=data, is_extended_id=False))
        got = recv(b, "PEDALS")
        assert bytes(got.data) == data
        pedals_values = msg.decode(data, decode_choices=False)

    def replay_a_can_utils_log():
        out = subprocess.run(
            [replay_bin, fixture, f"tcp://{host}:{port}/can0", "--fast", "--iface", "vcan0"],
            capture_output=True, text=True, timeout=60,
        )
        assert out.returncode == 0, out.stderr
        assert "sent 5 frames, skipped 3 lines" in out.stdout, out.stdout
        want = [(0x080, False, "a3105a00f4ff0200"), (0x081, False, "5c10a60f00000000"),
                (0x120, False, "1d2204001d000a0a"), (0x1ABCDEF0, True, "deadbeef"), (0x7FF, False, "")]
        for bus in (a, b):
            for wid, ext, data in want:
                got = recv(bus, f"replayed {wid:#x}")
                assert (got.arbitration_id, got.is_extended_id, bytes(got.data).hex()) == (wid, ext, data), got

    def idle_clients_do_not_lock_out_python_can():
        n_idle = 1000
        need = n_idle + 100
        soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
        if soft < need:
            assert hard >= need, f"needs {need} file descriptors, the hard limit is {hard} (ulimit -Hn)"
            resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))
        idle = [socket.create_connection((host, port)) for _ in range(n_idle)]
        try:
            # python-can's handshake would wait for ever on a server that stopped accepting:
            # its socket gets a timeout (receiving goes through select, unaffected).
            socket.setdefaulttimeout(RECV_TIMEOUT)
            try:
                t0 = time.time()
                c = can.Bus(interface="socketcand", channel="can0", host=host, port=port)
                joined = time.time() - t0
            finally:
                socket.setdefaulttimeout(None)
            try:
                hello = can.Message(arbitration_id=0x5A0, data=b"\x01\x02\x03", is_extended_id=False)
                c.send(hello)
                same_frame(recv(a, "the new client's frame at A"), hello)
                same_frame(recv(b, "the new client's frame at B"), hello)
                back = can.Message(arbitration_id=0x5A1, data=b"\x04", is_extended_id=False)
                a.send(back)
                same_frame(recv(c, "A's frame at the new client"), back)
                same_frame(recv(b, "A's frame at B"), back)
            finally:
                c.shutdown()
            print(f"     python-can joined behind {n_idle} idle TCP clients in {joined * 1000:.1f} ms",
                  flush=True)
        finally:
            for s in idle:
                s.close()

    check("frames pass between two python-can clients, never echoed", a_to_b)
    check("rust responder on the in-process bus answers through the server", rust_responder_answers)
    check("2000-frame burst arrives complete and in order", burst_2000_in_order)
    check("a DBC frame encoded by cantools crosses the bus unchanged", dbc_frame_through_bus)
    check("a can-utils candump file replays onto the server over tcp://", replay_a_can_utils_log)
    check("1,000 idle TCP clients: python-can still joins and exchanges frames",
          idle_clients_do_not_lock_out_python_can)

    a.shutdown()
    b.shutdown()
    server.stdin.close()
    server.wait(timeout=30)

    def log_decodes_in_cantools():
        with open(log_path) as f:
            lines = f.read().splitlines()
        # every frame above: 4 + 1 + 32 + 2000 + 1 + 5 replayed + 2 beside the idle clients
        assert len(lines) == 4 + 1 + 32 + 2000 + 1 + 5 + 2, len(lines)
        assert lines[0].endswith(" can0 123#11223344"), lines[0]
        pedal_lines = [l for l in lines if " can0 200#" in l]
        assert len(pedal_lines) == 1, pedal_lines
        out = subprocess.run(
            [sys.executable, "-m", "cantools", "decode", "--single-line", "--no-decode-choices", dbc_path],
            input=pedal_lines[0] + "\n", capture_output=True, text=True, check=True,
        ).stdout
        assert "PEDALS(" in out, out
        for name in ("ACCEL_PEDAL", "DECEL_PEDAL", "SEAT_POS"):
            want = pedals_values[name]
            field = out.split(f"{name}: ")[1].split(",")[0].split(")")[0].split()[0]
            assert abs(float(field) - want) < 1e-9, (name, field, want)

    check("the server's candump log decodes in cantools", log_decodes_in_cantools)

    def log_parses_with_can_utils():
        # canplayer itself needs an AF_CAN socket (none on this kernel; the VM stage has one).
        # log2long reads the same `(secs.usecs) iface frame` lines through can-utils' own
        # parse_canframe (the parser canplayer uses) and stops with status 1 on the first line
        # it refuses, so every frame of the log must come out, with its id and bytes.
        with open(log_path) as f:
            lines = f.read().splitlines()
        out = subprocess.run(["log2long"], input="\n".join(lines) + "\n", capture_output=True,
                             text=True, timeout=60)
        assert out.returncode == 0, f"log2long refused the log: {out.stderr.strip()}"
        got = out.stdout.splitlines()
        assert len(got) == len(lines), (len(got), len(lines))
        for src, parsed in zip(lines, got):
            stamp, iface, frame = src.split()
            can_id, data = frame.split("#", 1)
            fields = parsed.split()
            assert fields[:3] == [stamp, iface, can_id], (src, parsed)
            n = len(data) // 2
            assert fields[3] == f"[{n}]", (src, parsed)
            assert fields[4:4 + n] == [data[2 * i:2 * i + 2] for i in range(n)], (src, parsed)

    check("the server's candump log is read by can-utils' frame parser (log2long)",
          log_parses_with_can_utils)
    print(f"{results['passed']} passed, {results['failed']} failed")
    sys.exit(1 if results["failed"] else 0)


if __name__ == "__main__":
    main()
