# bench: the end-to-end bench on real SocketCAN in LOCKSTEP (the functional check). Three
# processes on vcan0 (see lib.sh run_lockstep):
#   wipcar-gateway demo --fast --bus vcan0 --scenario scenarios/paper.toml --duration 22
#   wipcar-sim-ecu --bus vcan0 --clock lockstep --fast ... (the vehicle, the step master, started
#                                                         by the demo)
#   candump -l vcan0                                      (independent recorder)
# unpaced, with the production timeouts: an emulated CPU's stall pauses the world. The host
# (check.py) checks the summary against the demo's bounds, the gateway's can.log against the
# host's in-process `demo --fast` byte for byte, and decodes the candump log with cantools.
# Usage: sh bench.sh OUTDIR | --budget | --scenario | --duration
SCENARIO=scenarios/paper.toml
DURATION=22
[ "$1" = --scenario ] && { echo "$SCENARIO"; exit 0; }
[ "$1" = --duration ] && { echo "$DURATION"; exit 0; }
[ "$1" = --budget ] && { echo 240; exit 0; }
. tests/lib.sh
run_lockstep "$1" bench "$SCENARIO" "$DURATION"
