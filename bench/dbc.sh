#!/usr/bin/env bash
# wipcar-dbc speed, Rust vs cantools in the same run:
#   1. criterion bench dbc/benches/decode.rs: decode + E2E check of every wipcar.dbc message;
#   2. tests/python/dbc_bench.py: cantools decode of the same frames, then the table of medians
#      per frame and the ratio.
# Usage: bash bench/dbc.sh [criterion args, e.g. --measurement-time 5]
# Figures are wall clock: on a busy machine both sides slow down; the load is printed.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${WIPCAR_PYTHON:-$PWD/.venv/bin/python}
[ -x "$PY" ] || { echo "bench/dbc.sh: no python with cantools at $PY (run tests/run-all.sh once or set WIPCAR_PYTHON)" >&2; exit 1; }
TARGET=$(cargo metadata --format-version 1 --no-deps | "$PY" -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])')
echo "== load average: $(cut -d' ' -f1-3 /proc/loadavg) on $(nproc) cores"
cargo bench -p wipcar-dbc --bench decode -- "$@"
echo "== cantools"
"$PY" tests/python/dbc_bench.py --criterion-dir "$TARGET/criterion/dbc_decode_e2e"
echo "== load average: $(cut -d' ' -f1-3 /proc/loadavg)"
