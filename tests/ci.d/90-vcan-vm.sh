#!/usr/bin/env bash
# Stage 90: the SocketCAN path on a real kernel. Boots Debian's kernel under QEMU (TCG) with the
# binaries (the ci profile) in an initramfs and runs, on vcan0 (see docs/vcan-vm.md):
#  - probe, drivers: the vcan round trips and the wipcar-drivers vcan-tests;
#  - bench, fault: the functional checks, in LOCKSTEP (the demo with the vehicle as a second
#    process, stepping together through SIM_CLOCK/SIM_SYNC on vcan0) with the production
#    timeouts: within the demo's bounds, the IMU silence detected on time, and each can.log byte
#    for byte the host's in-process `demo --fast`;
#  - wallbench, latency: timing benchmarks on the wall clock (relaxed tolerances for the emulated
#    CPU, printed beside the figures); they fail only on a functional error.
# No part is rerun: a lockstep part cannot fail on a stalled host, and a benchmark reports a
# stall instead of failing on it. WIPCAR_VCAN_VM_TESTS=probe,drivers (a comma-separated list)
# runs a subset. Fails on any part that did not run or did not pass; prints the guest's console
# then.
set -euo pipefail
cd "$(dirname "$0")/../.."
t0=$(date +%s)
all=probe,drivers,bench,fault,wallbench,latency
tests="${WIPCAR_VCAN_VM_TESTS:-$all}"
[ "$tests" = all ] && tests="$all"
rc=0
bash tests/vcan-vm/run.sh --tests "$tests" || rc=$?
echo "stage 90-vcan-vm: wall time $(( $(date +%s) - t0 )) s, exit status $rc"
exit "$rc"
