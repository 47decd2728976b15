#!/usr/bin/env bash
# Bring up a virtual CAN interface on a Linux host whose kernel has CAN (not this project's CI
# machine: there the SocketCAN tests run in the QEMU guest of tests/vcan-vm/run.sh).
# Usage: sudo scripts/vcan-setup.sh [IFACE [FD_IFACE]]   (default vcan0 vcan1; idempotent)
# IFACE gets the classic MTU (16, CAN_MTU), FD_IFACE the CAN FD one (72), as in the VM guest
# (tests/vcan-vm/guest/init): the drivers' FD tests use both ($WIPCAR_VCAN, $WIPCAR_VCAN_FD).
# Then:  cargo test -p wipcar-drivers --features vcan-tests --release
set -euo pipefail
IFACE=${1:-vcan0}
FD_IFACE=${2:-vcan1}
if ! modprobe vcan 2>/dev/null; then
  echo "vcan-setup: cannot load the vcan module (kernel without CONFIG_CAN_VCAN?)." >&2
  echo "            Use the VM harness instead: bash tests/vcan-vm/run.sh --tests drivers" >&2
  exit 1
fi
modprobe can-raw 2>/dev/null || true
# A vcan is created with CANFD_MTU; the MTU can only change while the interface is down.
for pair in "$IFACE:16" "$FD_IFACE:72"; do
  dev=${pair%%:*} mtu=${pair##*:}
  if ! ip link show "$dev" >/dev/null 2>&1; then
    ip link add dev "$dev" type vcan
  fi
  ip link set down "$dev"
  ip link set "$dev" mtu "$mtu"
  ip link set up "$dev"
  ip -details link show "$dev"
done
echo "vcan-setup: $IFACE (classic, MTU 16) and $FD_IFACE (CAN FD, MTU 72) are up"
