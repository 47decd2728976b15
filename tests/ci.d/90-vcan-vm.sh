#!/usr/bin/env bash
# Stage 90: the SocketCAN path on a real kernel. Boots Debian's kernel under QEMU (TCG) with the
# release binaries in an initramfs and runs, on vcan0: the probe, the wipcar-drivers vcan-tests,
# the 20 s end-to-end bench (sim-ecu + gateway + candump as three processes), the IMU-silence
# fault, and the latency baseline (vcan_echo). See docs/vcan-vm.md. Fails on any part that did
# not run or did not pass; prints the guest's console then.
set -euo pipefail
cd "$(dirname "$0")/../.."
t0=$(date +%s)
rc=0
# WIPCAR_VCAN_VM_TESTS (comma-separated) narrows the parts; default: all of them. Whatever is
# left out is printed, so a narrowed stage never passes for the whole harness unseen.
tests="${WIPCAR_VCAN_VM_TESTS:-probe,drivers,bench,fault,latency}"
[ "$tests" = probe,drivers,bench,fault,latency ] || echo "stage 90-vcan-vm: only $tests (WIPCAR_VCAN_VM_TESTS)"
bash tests/vcan-vm/run.sh --tests "$tests" || rc=$?
echo "stage 90-vcan-vm: wall time $(( $(date +%s) - t0 )) s, exit status $rc"
exit "$rc"
