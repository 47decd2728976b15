# fault: one fault end to end on real SocketCAN: IMU silence (scenarios/faults-imu-silence.toml:
# the simulated IMU stops sending at t = 12 s for 0.3 s). Same three processes as the bench, run
# to 14 s. The host (check.py) requires the summary to list the fault with its detection time and
# torque_off, and the candump log to show GW_STATE FAULT and only zero-torque, disabled wheel
# commands while the fault lasts.
# Usage: sh fault.sh OUTDIR | --budget | --scenario
SCENARIO=scenarios/faults-imu-silence.toml
DURATION=14
[ "$1" = --scenario ] && { echo "$SCENARIO"; exit 0; }
[ "$1" = --budget ] && { echo $((DURATION + 40)); exit 0; }
. tests/lib.sh
run_bench "$1" fault "$SCENARIO" "$DURATION" --allow-sequence-gaps
