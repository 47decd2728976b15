#!/usr/bin/env bash
# Stage 30, wipcar-drivers: python-can's socketcand client against our socketcand server
# (frames both ways, a Rust peer on the in-process bus, a burst, python-can joining behind 1,000
# idle TCP clients, a candump log decoded by
# cantools and read by can-utils' log2long (canplayer's frame parser; canplayer itself needs
# AF_CAN), a can-utils candump file replayed over tcp:// by the candump_replay example).
# The Rust tests of the crate run in the nextest step; the SocketCAN tests run in the vcan VM
# stage (90).
set -euo pipefail
cd "$(dirname "$0")/../.."
. tests/ci-profile.sh
PY=${WIPCAR_PYTHON:-.venv/bin/python}
"$PY" -c 'import can, cantools' || { echo "30-drivers: python-can/cantools missing in $PY" >&2; exit 1; }
command -v log2long >/dev/null || { echo "30-drivers: log2long missing (apt package can-utils)" >&2; exit 1; }
cargo build -p wipcar-drivers --example socketcand_server --example candump_replay --locked --quiet --profile "$CI_PROFILE"
SERVER="$CI_BIN_DIR/examples/socketcand_server"
REPLAY="$CI_BIN_DIR/examples/candump_replay"
for b in "$SERVER" "$REPLAY"; do [ -x "$b" ] || { echo "30-drivers: $b was not built" >&2; exit 1; }; done
timeout 300 "$PY" tests/python/drivers_socketcand.py "$SERVER" dbc/wipcar.dbc "$REPLAY" \
  drivers/tests/fixtures/can-utils.log
