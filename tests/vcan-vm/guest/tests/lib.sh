# Helpers shared by the guest tests (sourced; busybox sh).

# wait_for FILE PATTERN TRIES: poll in 10 ms steps until FILE has a line matching PATTERN.
wait_for() {
  _i=0
  while ! grep -q "$2" "$1" 2>/dev/null; do
    _i=$((_i + 1)); [ "$_i" -gt "$3" ] && return 1
    usleep 10000
  done
}

# start_candump DIR: can-utils' candump -l on vcan0 as an independent recorder, writing its
# candump-<date>.log in DIR (-r: an 8 MiB socket buffer, so a stalled emulated CPU does not make
# it drop frames); returns once the log file exists (candump has bound its socket).
start_candump() {
  mkdir -p "$1/candump"
  ( cd "$1/candump" && exec candump -l -r 8388608 vcan0 ) &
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

# run_bench OUTDIR NAME SCENARIO DURATION: the simulated vehicle and the gateway as two
# processes on vcan0 for DURATION s of real time, candump -l recording the bus beside them.
# Leaves OUTDIR/summary.json (the gateway's), OUTDIR/candump.log, and each process's output.
run_bench() {
  out="$1"; name="$2"; scenario="$3"; duration="$4"
  [ -f "$scenario" ] || { echo "$name: FAIL: scenario $scenario is not in the guest"; return 1; }
  start_candump "$out" || return 1
  echo "$name: wipcar-sim-ecu --bus vcan0 --scenario $scenario"
  wipcar-sim-ecu --bus vcan0 --scenario "$scenario" >"$out/sim-ecu.txt" 2>&1 &
  sim=$!
  echo "$name: wipcar-gateway demo --bus vcan0 --scenario $scenario --duration $duration --out $out/gateway"
  wipcar-gateway demo --bus vcan0 --scenario "$scenario" --duration "$duration" --out "$out/gateway" \
    >"$out/gateway.txt" 2>&1
  gw_rc=$?
  kill -INT $sim 2>/dev/null
  wait $sim
  sim_rc=$?
  stop_candump "$out"
  echo "---- $name: gateway output (exit status $gw_rc) ----"; tail -n 40 "$out/gateway.txt"
  echo "---- $name: sim-ecu output (exit status $sim_rc) ----"; tail -n 20 "$out/sim-ecu.txt"
  [ -f "$out/gateway/summary.json" ] && cp "$out/gateway/summary.json" "$out/summary.json"
  [ "$gw_rc" = 0 ] || { echo "$name: FAIL: wipcar-gateway exited with status $gw_rc"; return 1; }
  [ -f "$out/summary.json" ] || { echo "$name: FAIL: the gateway wrote no summary.json"; return 1; }
  # sim-ecu stopped by SIGINT: 0, or 130 if it does not catch it.
  case "$sim_rc" in 0|130) ;; *) echo "$name: FAIL: wipcar-sim-ecu exited with status $sim_rc"; return 1 ;; esac
}
