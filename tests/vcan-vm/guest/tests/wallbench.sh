# wallbench: the end-to-end bench on real SocketCAN on the WALL CLOCK (--clock wall: free-running
# threads, the vehicle's timing), a timing benchmark. Three processes on vcan0 (lib.sh run_bench):
#   wipcar-gateway demo --clock wall --bus vcan0 --scenario scenarios/paper.toml --duration 22
#   wipcar-sim-ecu --bus vcan0 --scenario scenarios/paper.toml (the vehicle, started by the demo)
#   candump -l vcan0                                              (independent recorder)
# for DURATION s of real time, with the relaxed tolerances of tests/vcan-vm/gateway-vm.toml. The
# guest only runs them and requires clean exits; the host (check.py) prints the figures and fails
# only on a functional error (a corrupt frame, an error the gateway or the vehicle counted on its
# own socket, torque not off in a FAULT or ESTOP, a bound missed with no fault and no host
# stall seen); here the log is also replayed through the
# project's own reader, its counter sequence a figure (--sequence-figures: candump's socket is
# an observer, and a stalled vCPU makes the kernel hand it frames late and out of order).
# Usage: sh wallbench.sh OUTDIR | --budget | --scenario | --duration
SCENARIO=scenarios/paper.toml
DURATION=22
[ "$1" = --scenario ] && { echo "$SCENARIO"; exit 0; }
[ "$1" = --duration ] && { echo "$DURATION"; exit 0; }
[ "$1" = --budget ] && { echo $((DURATION + 40)); exit 0; }
. tests/lib.sh
run_bench "$1" wallbench "$SCENARIO" "$DURATION" --sequence-figures
