#!/usr/bin/env bash
# Stage 25, wipcar-dbc on real vehicles' DBCs (dbc/fixtures/opendbc, MIT): every vendored file
# loads in cantools (non-strictly) and in `wipcar-dbc check`, and `wipcar-dbc decode` of random
# frames of every message (FD included, fixed seed) agrees with cantools' decode_message frame
# by frame (tests/python/dbc_real_crosscheck.py). cantools missing is a failure.
set -euo pipefail
cd "$(dirname "$0")/../.."
. tests/ci-profile.sh
PY=${WIPCAR_PYTHON:?25-dbc-real: WIPCAR_PYTHON is not set (tests/run-all.sh sets it to the venv python)}
"$PY" -c 'import cantools' || { echo "25-dbc-real: cantools missing in $PY" >&2; exit 1; }
cargo build -p wipcar-dbc --bin wipcar-dbc --locked --quiet --profile "$CI_PROFILE"
BIN="$CI_BIN_DIR/wipcar-dbc"
[ -x "$BIN" ] || { echo "25-dbc-real: $BIN was not built" >&2; exit 1; }
shopt -s nullglob
FILES=(dbc/fixtures/opendbc/*.dbc)
[ "${#FILES[@]}" -ge 5 ] || { echo "25-dbc-real: expected the vendored DBCs in dbc/fixtures/opendbc, found ${#FILES[@]}" >&2; exit 1; }
timeout 900 "$PY" tests/python/dbc_real_crosscheck.py --bin "$BIN" --frames 20 --seed 1 "${FILES[@]}"
# A malformed log line is a one-line error naming the line, not a panic.
set +e
ERR=$(printf '(1.0) can0 123#00\nnot a candump line\n' | "$BIN" decode --dbc dbc/wipcar.dbc 2>&1 >/dev/null)
RC=$?
set -e
[ "$RC" -eq 1 ] && [ "$ERR" = "wipcar-dbc: <stdin>:2: malformed candump line: expected \`(timestamp) interface ID#DATA\`" ] \
  || { echo "25-dbc-real: malformed line gave rc=$RC: $ERR" >&2; exit 1; }
echo "25-dbc-real: ok"
