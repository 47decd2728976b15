# fault: one fault end to end on real SocketCAN, in lockstep with the production timeouts: IMU
# silence (scenarios/faults-imu-silence.toml: the simulated IMU stops sending at t = 12 s for
# 0.3 s). Same three processes as the bench, run to 14 s. The host (check.py) requires the
# summary to list the fault with its detection time and torque_off, the gateway's can.log
# (simulated time) to show GW_STATE FAULT and zero torque within one control period after the
# 10 ms timeout and only zero-torque, disabled wheel commands while the fault lasts, and to be
# byte for byte the host's in-process run.
# Usage: sh fault.sh OUTDIR | --budget | --scenario | --duration
SCENARIO=scenarios/faults-imu-silence.toml
DURATION=14
[ "$1" = --scenario ] && { echo "$SCENARIO"; exit 0; }
[ "$1" = --duration ] && { echo "$DURATION"; exit 0; }
[ "$1" = --budget ] && { echo 180; exit 0; }
. tests/lib.sh
run_lockstep "$1" fault "$SCENARIO" "$DURATION" --allow-sequence-gaps
