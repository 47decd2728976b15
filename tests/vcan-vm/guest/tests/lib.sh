# Helpers shared by the guest tests (sourced; busybox sh).

# wait_for FILE PATTERN TRIES: poll in 10 ms steps until FILE has a line matching PATTERN.
wait_for() {
  _i=0
  while ! grep -q "$2" "$1" 2>/dev/null; do
    _i=$((_i + 1)); [ "$_i" -gt "$3" ] && return 1
    usleep 10000
  done
}

# kernel_drops: the kernel's counts of frames it dropped, summed over CPUs: the input backlogs
# (/proc/net/softnet_stat, second column, hex) and vcan0's own rx/tx drop counters. Printed
# before and after each part, so a lost frame is attributed to the kernel or not.
kernel_drops() {
  _s=0
  while read -r _a _b _rest; do _s=$((_s + 0x$_b)); done </proc/net/softnet_stat
  echo "backlog $_s vcan0 rx_dropped $(cat /sys/class/net/vcan0/statistics/rx_dropped) tx_dropped $(cat /sys/class/net/vcan0/statistics/tx_dropped)"
}

# start_candump DIR: can-utils' candump -l on vcan0 as an independent recorder, writing its
# candump-<date>.log in DIR (-r: an 8 MiB socket buffer, so a stalled emulated CPU does not make
# it drop frames); returns once the log file exists (candump has bound its socket). It runs
# SCHED_FIFO at priority 90, above the gateway's and the vehicle's real-time threads: as a
# normal process it was starved by them on the wall clock, its socket queue overflowed and its
# log missed a third of the bus (CI, 2026-12-17), while the gateway's own recording had it all.
start_candump() {
  mkdir -p "$1/candump"
  ( cd "$1/candump" && exec chrt -f 90 candump -l -r 8388608 vcan0 ) &
  CANDUMP_PID=$!
  _i=0
  until ls "$1"/candump/candump-*.log >/dev/null 2>&1; do
    _i=$((_i + 1)); [ "$_i" -gt 500 ] && { echo "candump -l wrote no log file"; return 1; }
    usleep 10000
  done
}

# stop_candump DIR: stop candump (SIGINT: it flushes and closes its log) and move its log to
# DIR/candump.log.
stop_candump() {
  kill -INT "$CANDUMP_PID" 2>/dev/null
  wait "$CANDUMP_PID" 2>/dev/null
  mv "$1"/candump/candump-*.log "$1/candump.log" && rmdir "$1/candump"
  echo "candump -l: $(wc -l <"$1/candump.log") frames in $1/candump.log"
}

# run_bench OUTDIR NAME SCENARIO DURATION: the gateway's real-time demo on vcan0 for DURATION s:
# `wipcar-gateway demo --bus vcan0` starts the simulated vehicle as its own process
# (`wipcar-sim-ecu --bus vcan0 --scenario SCENARIO --out OUTDIR/gateway/sim`, the binary beside
# it), and candump -l records the bus as a third, independent process. Then the candump log is
# replayed through the project's reader and decoder (vcan_log_check). Leaves OUTDIR/summary.json,
# OUTDIR/candump.log, OUTDIR/gateway/ (the demo's files), and each program's output.
# The gateway runs with the VM's timing tolerances, `--config tests/vcan-vm/gateway-vm.toml`
# (relaxed node timeouts for an emulated CPU; why, in that file): the output must say so.
# The simulated vehicle runs the scenario with tests/vcan-vm/scenario-vm.toml appended (its motor
# watchdog relaxed for the same reason); the composed file is OUTDIR/scenario-vm.toml.
VM_CONFIG=tests/vcan-vm/gateway-vm.toml
VM_SCENARIO_EXTRA=tests/vcan-vm/scenario-vm.toml
run_bench() {
  out="$1"; name="$2"; scenario="$3"; duration="$4"; shift 4
  [ -f "$scenario" ] || { echo "$name: FAIL: scenario $scenario is not in the guest"; return 1; }
  [ -f "$VM_CONFIG" ] || { echo "$name: FAIL: $VM_CONFIG is not in the guest"; return 1; }
  [ -f "$VM_SCENARIO_EXTRA" ] || { echo "$name: FAIL: $VM_SCENARIO_EXTRA is not in the guest"; return 1; }
  { cat "$scenario"; echo; cat "$VM_SCENARIO_EXTRA"; } >"$out/scenario-vm.toml"
  echo "$name: scenario $scenario + $VM_SCENARIO_EXTRA ($(grep -v '^#' "$VM_SCENARIO_EXTRA" | grep -v '^\[' | tr '\n' ' '))"
  scenario="$out/scenario-vm.toml"
  echo "$name: kernel drops before: $(kernel_drops)"
  start_candump "$out" || return 1
  # How busy the two emulated CPUs are: top every 5 s while the demo runs (printed at the end).
  ( while :; do top -b -n 1 | head -n 12; echo; sleep 5; done ) >"$out/top.txt" 2>&1 &
  top_pid=$!
  cpu0=$(head -n 1 /proc/stat)
  # The gateway's control thread on vCPU 1 ([realtime] cpu in $VM_CONFIG), the vehicle's timing
  # thread on vCPU 0 (--sim-cpu): each sender stays on one CPU, so vcan keeps its frames in order
  # (docs/vcan-vm.md), and neither waits for the other's CPU.
  echo "$name: wipcar-gateway demo --clock wall --bus vcan0 --scenario $scenario --duration $duration --config $VM_CONFIG --sim-cpu 0 --out $out/gateway"
  wipcar-gateway demo --clock wall --bus vcan0 --scenario "$scenario" --duration "$duration" --out "$out/gateway" \
    --dbc dbc/wipcar.dbc --mavlink udpout:127.0.0.1:14550 --config "$VM_CONFIG" --sim-cpu 0 \
    >"$out/gateway.txt" 2>&1
  gw_rc=$?
  cpu1=$(head -n 1 /proc/stat)
  kill $top_pid 2>/dev/null; wait $top_pid 2>/dev/null
  stop_candump "$out"
  echo "$name: kernel drops after: $(kernel_drops)"
  # Guest CPU use over the run, all vCPUs: 100 - idle share of the jiffies that passed.
  echo "$cpu0 $cpu1" | awk '{ for (i = 2; i <= 11; i++) { a += $i; b += $(i + 11) } ;
    idle = ($(16) + $(17)) - ($5 + $6); printf "'"$name"': guest CPU busy %.0f%% of 2 vCPUs over the run\n", 100 * (1 - idle / (b - a)) }'
  echo "---- $name: top in the guest, middle of the run ----"
  awk 'BEGIN { RS = "" } NR == 3' "$out/top.txt"
  echo "---- $name: gateway output (exit status $gw_rc, last lines) ----"
  tr '\r' '\n' <"$out/gateway.txt" | grep -v '^ *$' | tail -n 40
  echo "---- end of gateway output ----"
  [ "$gw_rc" = 0 ] || { echo "$name: FAIL: wipcar-gateway demo exited with status $gw_rc"; return 1; }
  [ -f "$out/gateway/summary.json" ] || { echo "$name: FAIL: the gateway wrote no summary.json"; return 1; }
  grep "^wipcar-gateway demo: --config $VM_CONFIG sets " "$out/gateway.txt" >"$out/config-in-force.txt" \
    || { echo "$name: FAIL: the gateway did not report the VM config $VM_CONFIG in force"; return 1; }
  cat "$out/config-in-force.txt"
  cp "$out/gateway/summary.json" "$out/summary.json"
  # Keep the result tar small: the figures and run.csv stay in the guest.
  rm -f "$out"/gateway/*.png "$out"/gateway/telemetry.tlog
  echo "$name: vcan_log_check --dbc dbc/wipcar.dbc $out/candump.log $*"
  vcan_log_check --dbc dbc/wipcar.dbc "$out/candump.log" "$@" || { echo "$name: FAIL: the project's reader refused the candump log"; return 1; }
}

# run_lockstep OUTDIR NAME SCENARIO DURATION [vcan_log_check options]: the gateway's demo on vcan0
# in LOCKSTEP, unpaced (`wipcar-gateway demo --fast --bus vcan0`): the demo starts the simulated
# vehicle as the step master (`wipcar-sim-ecu --bus vcan0 --clock lockstep --fast`), and both
# step together through SIM_CLOCK/SIM_SYNC (dbc/sim.dbc) on the bus itself; candump -l records
# the bus as a third process. The production timeouts: $LOCKSTEP_CONFIG only pins the gateway's
# sending thread to vCPU 1 and --sim-cpu 0 the vehicle's to vCPU 0 (an ordering fix for vcan,
# not a tolerance: see tests/vcan-vm/gateway-vm.toml). Leaves OUTDIR/summary.json,
# OUTDIR/candump.log (with the SIM_ frames), OUTDIR/gateway/ (the demo's files: can.log on
# simulated time, without them).
LOCKSTEP_CONFIG=tests/vcan-vm/lockstep-vm.toml
run_lockstep() {
  out="$1"; name="$2"; scenario="$3"; duration="$4"; shift 4
  [ -f "$scenario" ] || { echo "$name: FAIL: scenario $scenario is not in the guest"; return 1; }
  [ -f "$LOCKSTEP_CONFIG" ] || { echo "$name: FAIL: $LOCKSTEP_CONFIG is not in the guest"; return 1; }
  echo "$name: kernel drops before: $(kernel_drops)"
  start_candump "$out" || return 1
  t0=$(date +%s)
  echo "$name: wipcar-gateway demo --fast --bus vcan0 --scenario $scenario --duration $duration --config $LOCKSTEP_CONFIG --sim-cpu 0 --out $out/gateway"
  wipcar-gateway demo --fast --bus vcan0 --scenario "$scenario" --duration "$duration" --out "$out/gateway" \
    --dbc dbc/wipcar.dbc --mavlink udpout:127.0.0.1:14550 --config "$LOCKSTEP_CONFIG" --sim-cpu 0 \
    >"$out/gateway.txt" 2>&1
  gw_rc=$?
  echo "$name: the demo took $(( $(date +%s) - t0 )) s of wall time for $duration s of simulated time"
  stop_candump "$out"
  echo "$name: kernel drops after: $(kernel_drops)"
  echo "---- $name: gateway output (exit status $gw_rc, last lines) ----"
  tr '\r' '\n' <"$out/gateway.txt" | grep -v '^ *$' | tail -n 30
  echo "---- end of gateway output ----"
  [ "$gw_rc" = 0 ] || { echo "$name: FAIL: wipcar-gateway demo exited with status $gw_rc"; return 1; }
  [ -f "$out/gateway/summary.json" ] || { echo "$name: FAIL: the gateway wrote no summary.json"; return 1; }
  grep "^wipcar-gateway demo: --config $LOCKSTEP_CONFIG sets " "$out/gateway.txt" >"$out/config-in-force.txt" \
    || { echo "$name: FAIL: the gateway did not report $LOCKSTEP_CONFIG in force"; return 1; }
  cat "$out/config-in-force.txt"
  cp "$out/gateway/summary.json" "$out/summary.json"
  rm -f "$out"/gateway/*.png "$out"/gateway/telemetry.tlog "$out"/gateway/run.csv
  echo "$name: vcan_log_check --dbc dbc/wipcar.dbc $out/candump.log --ignore-id 7F0 --ignore-id 7F1 $*"
  vcan_log_check --dbc dbc/wipcar.dbc "$out/candump.log" --ignore-id 7F0 --ignore-id 7F1 "$@" \
    || { echo "$name: FAIL: the project's reader refused the candump log"; return 1; }
}
