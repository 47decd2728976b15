#!/usr/bin/env bash
# Bring up a virtual CAN interface on a Linux host whose kernel has CAN (not this project's CI
# machine: there the SocketCAN tests run in the QEMU guest of tests/vcan-vm/run.sh).
# Usage: sudo scripts/vcan-setup.sh [IFACE]      (default vcan0; idempotent)
# Then:  cargo test -p wipcar-drivers --features vcan-tests --release
set -euo pipefail
IFACE=${1:-vcan0}
if ! modprobe vcan 2>/dev/null; then
  echo "vcan-setup: cannot load the vcan module (kernel without CONFIG_CAN_VCAN?)." >&2
  echo "            Use the VM harness instead: bash tests/vcan-vm/run.sh --tests drivers" >&2
  exit 1
fi
modprobe can-raw 2>/dev/null || true
if ! ip link show "$IFACE" >/dev/null 2>&1; then
  ip link add dev "$IFACE" type vcan
fi
ip link set up "$IFACE"
ip -details link show "$IFACE"
echo "vcan-setup: $IFACE is up"
