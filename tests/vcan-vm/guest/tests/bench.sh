# bench: the end-to-end bench on real SocketCAN. Three processes on vcan0 (see lib.sh run_bench):
#   wipcar-gateway demo --bus vcan0 --scenario scenarios/paper.toml --duration 22 (the gateway)
#   wipcar-sim-ecu --bus vcan0 --scenario scenarios/paper.toml (the vehicle, started by the demo)
#   candump -l vcan0                                              (independent recorder)
# for DURATION s of real time. The guest only runs them and requires clean exits; the host
# (check.py) checks the gateway's summary.json against the demo's bounds and decodes the candump
# log with cantools; here the log is also replayed through the project's own reader.
# Usage: sh bench.sh OUTDIR | --budget | --scenario
SCENARIO=scenarios/paper.toml
DURATION=22
[ "$1" = --scenario ] && { echo "$SCENARIO"; exit 0; }
[ "$1" = --budget ] && { echo $((DURATION + 40)); exit 0; }
. tests/lib.sh
run_bench "$1" bench "$SCENARIO" "$DURATION"
