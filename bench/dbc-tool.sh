#!/usr/bin/env bash
# `wipcar-dbc decode` vs `cantools decode` on a ~100 MB candump -l log (tests/python/dbc_tool_bench.py):
# random frames of every message of a real vehicle's DBC (default dbc/fixtures/opendbc/vw_pq.dbc:
# multiplexed messages, overlaps), the release build on the whole log; cantools on a 5 MB slice,
# its per-frame time extrapolated to the whole log (100 MB take cantools minutes).
# Usage: bash bench/dbc-tool.sh [--dbc FILE] [--mb 100] [--slice-mb 5] [--min-ratio 10]
# Figures are wall clock: on a busy machine both sides slow down; the load is printed.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${WIPCAR_PYTHON:-$PWD/.venv/bin/python}
[ -x "$PY" ] || { echo "bench/dbc-tool.sh: no python with cantools at $PY (run tests/run-all.sh once or set WIPCAR_PYTHON)" >&2; exit 1; }
TARGET=$(cargo metadata --format-version 1 --no-deps | "$PY" -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])')
cargo build --release -p wipcar-dbc --bin wipcar-dbc --quiet
echo "== load average: $(cut -d' ' -f1-3 /proc/loadavg) on $(nproc) cores"
"$PY" tests/python/dbc_tool_bench.py --bin "$TARGET/release/wipcar-dbc" "$@"
