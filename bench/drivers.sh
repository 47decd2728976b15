#!/usr/bin/env bash
# Throughput of the wipcar-drivers transports, printed as frames/s:
#   - criterion bench `transports` (drivers/benches/transports.rs): in-process bus in lock step
#     (try_send/try_recv, one thread), in-process bus with tokio tasks, and socketcand TCP
#     (our client -> our server -> our client), each moving batches of 10,000 frames;
#   - criterion bench `nodes`: ns per frame for ImuNode::handle (E2E check + decode + typed
#     value) and WheelNode::command (encode + COUNTER + CRC);
#   - the competing tool in the same run: python-can's socketcand client (the python-can of
#     .venv) sending N frames through the same server to a second python-can client.
# Usage: bash bench/drivers.sh [--quick]
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${WIPCAR_PYTHON:-.venv/bin/python}
QUICK=""
[ "${1:-}" = "--quick" ] && QUICK="--warm-up-time 1 --measurement-time 2"
TARGET=${CARGO_TARGET_DIR:-target}
out=$(mktemp)
trap 'rm -f "$out"' EXIT

echo "== criterion: cargo bench -p wipcar-drivers --bench transports"
cargo bench -p wipcar-drivers --bench transports --locked -- $QUICK 2>&1 | tee "$out" >/dev/null
rust_rows=$(awk '
  /^transport\// { name=$1; sub("transport/","",name); want=1 }
  /thrpt:/ && want { want=0; gsub(/[\[\]]/,""); for (i=1;i<=NF;i++) if ($i=="thrpt:") { v=$(i+3); u=$(i+4) }
             m = (u ~ /^G/) ? 1e9 : (u ~ /^M/) ? 1e6 : (u ~ /^K/) ? 1e3 : 1;
             printf "%-22s %14.0f\n", name, v*m }' "$out")
[ -n "$rust_rows" ] || { echo "bench/drivers.sh: no throughput lines in the criterion output" >&2; cat "$out" >&2; exit 1; }

echo "== criterion: cargo bench -p wipcar-drivers --bench nodes"
cargo bench -p wipcar-drivers --bench nodes --locked -- $QUICK 2>&1 | tee "$out" >/dev/null
node_rows=$(awk '
  /^node\// { name=$1; sub("node/","",name); want=1 }
  /time:/ && want { want=0; gsub(/[\[\]]/,""); for (i=1;i<=NF;i++) if ($i=="time:") { v=$(i+3); u=$(i+4) }
            m = (u=="ps") ? 0.001 : (u=="ns") ? 1 : (u=="ms") ? 1e6 : (u=="s") ? 1e9 : 1000;
            printf "%-22s %10.1f ns/frame\n", name, v*m }' "$out")
[ -n "$node_rows" ] || { echo "bench/drivers.sh: no time lines in the nodes bench output" >&2; cat "$out" >&2; exit 1; }

echo "== python-can socketcand client through the same server (competing tool)"
cargo build -p wipcar-drivers --example socketcand_server --release --locked --quiet
SERVER="$TARGET/release/examples/socketcand_server"
py_rate=$("$PY" - "$SERVER" <<'PYEOF'
import logging, subprocess, sys, time
import can
logging.getLogger("can").setLevel(logging.ERROR)
N = 20000
srv = subprocess.Popen([sys.argv[1], "--listen", "127.0.0.1:0"], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
host, port = srv.stdout.readline().split()[1].rsplit(":", 1)
a = can.Bus(interface="socketcand", channel="can0", host=host, port=int(port))
b = can.Bus(interface="socketcand", channel="can0", host=host, port=int(port))
msgs = [can.Message(arbitration_id=i % 0x800, data=i.to_bytes(8, "little"), is_extended_id=False) for i in range(N)]
t0 = time.perf_counter()
got = 0
W = 500  # windowed like the Rust bench, so nothing overflows
for start in range(0, N, W):
    for m in msgs[start:start + W]:
        a.send(m)
    while got < start + W:
        m = b.recv(timeout=10)
        assert m is not None and int.from_bytes(m.data, "little") == got, got
        got += 1
dt = time.perf_counter() - t0
a.shutdown(); b.shutdown(); srv.stdin.close(); srv.wait(timeout=30)
print(f"{N / dt:.0f}")
PYEOF
)
echo
echo "transport                    frames/s"
echo "$rust_rows"
printf "%-22s %14.0f\n" "python-can_socketcand" "$py_rate"
echo
echo "node driver work          time"
echo "$node_rows"
tcp=$(echo "$rust_rows" | awk '$1=="tcp_socketcand"{print $2}')
[ -n "$tcp" ] && awk -v r="$tcp" -v p="$py_rate" 'BEGIN { printf "Rust socketcand client / python-can client: %.1fx\n", r/p }'
