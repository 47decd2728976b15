#!/usr/bin/env bash
# The gateway's speed figures (issue 4), measured in one run on this machine:
#  - the machine's own wake-up latency, from rt-tests' cyclictest (the standard reference for a
#    real-time loop on Linux) with the loop's settings: one thread, SCHED_FIFO 10, CPU 0, 2 ms
#    period, memory locked, /dev/cpu_dma_latency held at 0 (cyclictest's default);
#  - in-process bus, real time, 500 Hz, the paper's simulated vehicle: IMU-frame-to-last-torque-
#    frame latency p50/p99 (split into wake-up and compute), period jitter p99 (and the IMU
#    frames' own), CPU % of one core of the gateway's threads (control thread + its tokio I/O
#    thread; the simulated vehicle's threads excluded); REPEAT pairs of runs, quiet and with a
#    flood of 10,000 frames/s of unrelated ids, and their medians; one run not pinned;
#  - pairs of pinned real-time runs writing can.log, and can.log with run.mcap, and the change;
#  - `demo --fast --no-mcap` of the 30 s paper scenario: wall time (its outputs, without drawing
#    the figures; target >= 200x real time), the same with run.mcap (what the recorder costs
#    unpaced), and the whole `demo --fast --bus tcp://127.0.0.1:0`
#    command (the vehicle as a second process in lockstep over socketcand, figures included;
#    target >= 10x).
# Usage: bash bench/gateway.sh [SECONDS_PER_RUN] [REPEAT]     (default 10 3)
# Needs root for SCHED_FIFO, pinning and /dev/cpu_dma_latency (it says so when refused).
set -euo pipefail
cd "$(dirname "$0")/.."
SECONDS_PER_RUN=${1:-10}
REPEAT=${2:-3}
if ! command -v cyclictest >/dev/null; then
    echo "installing rt-tests (cyclictest)..."
    if [ "$(id -u)" = 0 ]; then apt-get install -y -q rt-tests >/dev/null; else sudo apt-get install -y -q rt-tests >/dev/null; fi
fi
cargo build --release --locked -q -p wipcar-gateway -p wipcar-sim-ecu
TARGET_DIR=${CARGO_TARGET_DIR:-target}

echo "cyclictest (rt-tests $(dpkg-query -W -f='${Version}' rt-tests 2>/dev/null || echo '?')), ${SECONDS_PER_RUN} s: one SCHED_FIFO 10 thread on CPU 0 waking every 2 ms"
hist=$(mktemp)
trap 'rm -f "$hist"' EXIT
cyclictest -m -p 10 -i 2000 -t 1 -a 0 -D "$SECONDS_PER_RUN" -q -h 20000 >"$hist" 2>/dev/null
awk '/^[0-9]/ { n[$1 + 0] = $2; tot += $2 }
     /^# Max Latencies/ { max = $4 + 0 }
     END {
       if (tot == 0) { print "  cyclictest gave no samples"; exit 1 }
       split("0.5 0.99", qs, " "); c = 0
       for (i = 0; i <= 20000; i++) {
         c += n[i]
         for (k = 1; k <= 2; k++) if (!(k in got) && c >= qs[k] * tot) { got[k] = i }
       }
       printf "  wake-up latency p50 %d us  p99 %d us  max %d us  (%d wake-ups)\n", got[1], got[2], max, tot
     }' "$hist"

"$TARGET_DIR/release/wipcar-gateway" bench --seconds "$SECONDS_PER_RUN" --repeat "$REPEAT" --flood 10000
