# drivers: the SocketCAN transport's own tests (drivers/tests/vcan.rs, built with --features vcan-tests:
# send/receive, kernel filters, error frames and bus state, timestamps, two sockets on one
# interface, 100,000 frames with none lost), run from the
# package directory as cargo would, one test at a time (they share vcan0).
# Usage: sh drivers.sh OUTDIR | --budget
[ "$1" = --budget ] && { echo 120; exit 0; }
out="$1"
fail() { echo "drivers: FAIL: $*"; exit 1; }
[ -s /wipcar/drivers-tests.list ] || fail "no wipcar-drivers test executable in the guest"
cd /wipcar/drivers 2>/dev/null || { mkdir -p /wipcar/drivers && cd /wipcar/drivers; }
rc=0
total=0
for name in $(cat /wipcar/drivers-tests.list); do
  echo "drivers: running drivers-test-$name --test-threads=1"
  "/wipcar/bin/drivers-test-$name" --test-threads=1 >"$out/$name.txt" 2>&1
  r=$?
  cat "$out/$name.txt"
  n=$(sed -n 's/^test result: .*\. \([0-9]*\) passed;.*/\1/p' "$out/$name.txt" | tail -n1)
  [ "$r" = 0 ] || { echo "drivers: drivers-test-$name exited with status $r"; rc=1; }
  [ -n "$n" ] || { echo "drivers: drivers-test-$name printed no test result line"; rc=1; }
  total=$((total + ${n:-0}))
done
# The vcan tests proper: at least one test whose name says vcan or socketcan must have run.
vcan=$(cat "$out"/*.txt | grep -c -i -E '^test .*(vcan|socketcan).* \.\.\. ok$')
echo "drivers: $total tests passed in the guest, $vcan of them SocketCAN/vcan tests"
[ "$vcan" -gt 0 ] || fail "no SocketCAN/vcan test ran (is the vcan-tests feature wired to any test?)"
exit $rc
