#!/usr/bin/env bash
# Stage 90: the SocketCAN path on a real kernel. Boots Debian's kernel under QEMU (TCG) with the
# release binaries in an initramfs and runs, on vcan0: the probe, the wipcar-drivers vcan-tests,
# and, when asked for (see below), the 20 s end-to-end bench (sim-ecu + gateway + candump as three
# processes), the IMU-silence fault, and the latency baseline (vcan_echo). See docs/vcan-vm.md.
# Fails on any part it runs that did not run or did not pass; prints the guest's console then.
set -euo pipefail
cd "$(dirname "$0")/../.."
t0=$(date +%s)
rc=0
all=probe,drivers,bench,fault,latency
# By default the stage runs only the parts that pass reliably on the 2-core CI machine: probe and
# drivers. bench, fault and latency are real-time runs on an EMULATED CPU (TCG): with the VM's
# timing tolerances (tests/vcan-vm/gateway-vm.toml, scenario-vm.toml) they passed in some runs and
# failed in others on 2026-12-14 (bench 2 of 6, fault 4 of 6, latency 4 of 6 in the last runs):
# the guest switches between runs with ~2 % gateway overruns and runs with 60-75 % (host stalls of
# QEMU of 40-150 ms trip even the relaxed 40 ms IMU timeout). WIPCAR_VCAN_VM_TESTS=all (or a
# comma-separated list) runs them.
tests="${WIPCAR_VCAN_VM_TESTS:-probe,drivers}"
[ "$tests" = all ] && tests="$all"
if [ "$tests" != "$all" ]; then
  excluded=""
  for t in ${all//,/ }; do
    case ",$tests," in *",$t,"*) ;; *) excluded="$excluded $t" ;; esac
  done
  echo "################################################################################"
  echo "stage 90-vcan-vm: running only: $tests"
  echo "stage 90-vcan-vm: EXCLUDED:$excluded"
  echo "  why: real-time parts on an emulated CPU are not reliable on this CI machine yet"
  echo "  (bench passed 2 of 6, fault 4 of 6, latency 4 of 6 runs on 2026-12-14, with the VM's"
  echo "  timing tolerances; see tests/ci.d/90-vcan-vm.sh and docs/vcan-vm.md)."
  echo "  run them: WIPCAR_VCAN_VM_TESTS=all bash tests/ci.d/90-vcan-vm.sh"
  echo "################################################################################"
fi
bash tests/vcan-vm/run.sh --tests "$tests" || rc=$?
[ "$tests" = "$all" ] || echo "stage 90-vcan-vm: reminder: EXCLUDED$excluded (not run, not passed)"
echo "stage 90-vcan-vm: wall time $(( $(date +%s) - t0 )) s, exit status $rc"
exit "$rc"
