# latency: the baseline for the gateway's latency figure. cangen sends a request frame (id 0x7F0,
# 8 bytes, incrementing payload) every 2 ms, the IMU_TILT rate, for 5 s; vcan_echo answers each
# with 0x7F1 and the same payload; candump -l records both as an independent third process.
# The host (check.py) takes request -> reply from candump's kernel timestamps, the same way it
# takes IMU_TILT -> last wheel command from the wallbench's candump log, and prints the ratio.
# Usage: sh latency.sh OUTDIR | --budget
[ "$1" = --budget ] && { echo 25; exit 0; }
out="$1"
fail() { echo "latency: FAIL: $*"; exit 1; }
. tests/lib.sh

start_candump "$out"
vcan_echo vcan0 >"$out/echo.txt" 2>&1 &
echo_pid=$!
wait_for "$out/echo.txt" 'ready on vcan0' 500 || fail "vcan_echo never became ready: $(cat "$out/echo.txt")"
cangen vcan0 -g 2 -I 7F0 -L 8 -D i -n 2500 || fail "cangen failed"
usleep 100000   # let the last reply reach candump before stopping it
kill -INT $echo_pid 2>/dev/null
stop_candump "$out"
kill -0 $echo_pid 2>/dev/null && kill -KILL $echo_pid
req=$(grep -c ' 7F0#' "$out/candump.log")
rep=$(grep -c ' 7F1#' "$out/candump.log")
echo "latency: $req requests, $rep replies recorded by candump"
[ "$req" -ge 2400 ] || fail "candump recorded only $req of 2500 requests"
[ "$rep" -ge "$req" ] || fail "vcan_echo answered only $rep of $req requests"
