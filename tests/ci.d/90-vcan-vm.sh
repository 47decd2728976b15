#!/usr/bin/env bash
# Stage 90: the SocketCAN path on a real kernel. Boots Debian's kernel under QEMU (TCG) with the
# release binaries in an initramfs and runs, on vcan0: the probe, the wipcar-drivers vcan-tests,
# the 22 s end-to-end bench (sim-ecu + gateway + candump as three processes), the IMU-silence
# fault, and the latency baseline (vcan_echo). See docs/vcan-vm.md.
#
# The bench, fault and latency parts are real-time runs on an EMULATED CPU. On the 2-core CI
# machine the host now and then stops the emulated guest for tens of milliseconds (40-106 ms
# seen), longer than the VM's IMU timeout was until 2026-12-15 (40 ms; now 200 ms,
# tests/vcan-vm/gateway-vm.toml): the gateway then does what it must (IMU timeout: torque off)
# and the part fails. Measured on 2026-12-14 with 40 ms: bench 10 of 11 runs, fault 10 of 11,
# latency 11 of 11. So a real-time part that fails is run once more, in a new guest, and the
# stage passes only if that second run passes; the first run's verdict is printed first, and
# kept in out/vcan-vm-first/. probe and drivers are not timing-dependent and are never rerun. WIPCAR_VCAN_VM_TESTS=probe,drivers (a
# comma-separated list) runs a subset; WIPCAR_VCAN_VM_RETRY=0 turns the rerun off.
# Fails on any part that did not run or did not pass; prints the guest's console then.
set -euo pipefail
cd "$(dirname "$0")/../.."
t0=$(date +%s)
all=probe,drivers,bench,fault,latency
tests="${WIPCAR_VCAN_VM_TESTS:-$all}"
[ "$tests" = all ] && tests="$all"
retry="${WIPCAR_VCAN_VM_RETRY:-1}"
log=$(mktemp)
trap 'rm -f "$log"' EXIT

rc=0
bash tests/vcan-vm/run.sh --tests "$tests" 2>&1 | tee "$log" || rc=$?
if [ "$rc" != 0 ] && [ "$retry" != 0 ]; then
  # The parts that failed: a line "  <part>  FAILED..." of the report.
  failed=$(sed -n 's/^  \(probe\|drivers\|bench\|fault\|latency\) \+FAILED.*/\1/p' "$log" | sort -u | tr '\n' ' ')
  again=""
  for t in $failed; do
    case "$t" in
      bench|fault|latency) again="$again $t" ;;
      *) again=""; echo "stage 90-vcan-vm: $t failed: not timing-dependent, no rerun"; break ;;
    esac
  done
  # latency is computed from the bench's bus log: it needs the bench in the same guest.
  case " $again " in *" latency "*) case " $again " in *" bench "*) ;; *) again="bench $again" ;; esac ;; esac
  if [ -n "${again// /}" ]; then
    echo "################################################################################"
    echo "stage 90-vcan-vm: FIRST RUN FAILED for:$again (its report above; files in out/vcan-vm-first/)"
    echo "stage 90-vcan-vm: running them once more in a new guest"
    echo "################################################################################"
    rm -rf out/vcan-vm-first && cp -r out/vcan-vm out/vcan-vm-first
    list=$(echo $again | tr ' ' ',')
    rc=0
    bash tests/vcan-vm/run.sh --tests "$list" || rc=$?
    echo "stage 90-vcan-vm: second run of $list: exit status $rc"
  fi
fi
echo "stage 90-vcan-vm: wall time $(( $(date +%s) - t0 )) s, exit status $rc"
exit "$rc"
