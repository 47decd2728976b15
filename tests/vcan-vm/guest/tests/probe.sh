# probe: proves the path. vcan0 is a vcan link that is up; can-utils' cansend -> candump round
# trip; a Rust SocketCAN round trip (cansend -> vcan_echo, the release binary built on the host ->
# candump sees the echo with the same payload).
# Usage: sh probe.sh OUTDIR | --budget
[ "$1" = --budget ] && { echo 20; exit 0; }
out="$1"
fail() { echo "probe: FAIL: $*"; exit 1; }

/usr/sbin/ip -details link show vcan0 | tee "$out/link.txt"
grep -q 'vcan' "$out/link.txt" || fail "vcan0 is not of type vcan"
grep -q 'UP' "$out/link.txt" || fail "vcan0 is not up"

. tests/lib.sh

# 1. can-utils only. candump has no ready signal: resend until it has seen the frame. The same
# candump then records step 2, so it is known to be listening before the echo starts.
candump -L vcan0 >"$out/candump.log" &
dump=$!
i=0
until grep -q '123#11223344' "$out/candump.log"; do
  i=$((i + 1)); [ "$i" -gt 200 ] && { kill $dump; fail "candump never saw cansend's 123#11223344"; }
  cansend vcan0 123#11223344 || fail "cansend vcan0 failed"
  usleep 10000
done
echo "probe: cansend -> candump round trip ok after $i send(s): $(grep -m1 '123#' "$out/candump.log")"

# 2. Rust: vcan_echo (socketcan crate, release build from the host) answers 7F0#payload with
# 7F1#payload, once.
vcan_echo vcan0 --count 1 >"$out/echo.txt" 2>&1 &
echo_pid=$!
wait_for "$out/echo.txt" 'ready on vcan0' 500 || fail "vcan_echo never became ready: $(cat "$out/echo.txt")"
cansend vcan0 7F0#CAFEF00D01020304 || fail "cansend vcan0 failed"
wait $echo_pid || fail "vcan_echo exited with status $?: $(cat "$out/echo.txt")"
grep -q 'echoed 1 frames' "$out/echo.txt" || fail "vcan_echo did not report its echo: $(cat "$out/echo.txt")"
wait_for "$out/candump.log" '7F1#CAFEF00D01020304' 500 || { kill $dump; fail "candump saw no echo 7F1#CAFEF00D01020304"; }
kill $dump; wait $dump 2>/dev/null
echo "probe: Rust socketcan round trip ok: $(grep -m1 '7F0#' "$out/candump.log") -> $(grep -m1 '7F1#' "$out/candump.log")"
