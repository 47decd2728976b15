#!/usr/bin/env bash
# The gateway's speed figures (issue 4), measured in one run on this machine:
#  - in-process bus, real time, 500 Hz, the paper's simulated vehicle: IMU-frame-to-last-torque-
#    frame latency p50/p99, period jitter p99, CPU % of one core of the gateway's threads
#    (control thread + its tokio I/O thread; the simulated vehicle's threads excluded);
#  - the same with a flood of 10,000 frames/s of unrelated ids: period and latency p99 change;
#  - `demo --fast` of the 30 s paper scenario: wall time (without drawing the figures).
# Usage: bash bench/gateway.sh [SECONDS_PER_RUN]     (default 10)
# There is no competing tool for a CAN control loop to run beside it; the targets are printed.
set -euo pipefail
cd "$(dirname "$0")/.."
SECONDS_PER_RUN=${1:-10}
cargo build --release --locked -q -p wipcar-gateway
TARGET_DIR=${CARGO_TARGET_DIR:-target}
"$TARGET_DIR/release/wipcar-gateway" bench --seconds "$SECONDS_PER_RUN" --flood 10000
