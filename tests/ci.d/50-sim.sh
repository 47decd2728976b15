#!/usr/bin/env bash
# Stage 50, wipcar-sim-ecu: recordings of the simulated vehicle checked by independent tools.
# Runs the binary in virtual time (--fast) on the paper's scenario and on every fault scenario,
# then python-can parses each candump log, cantools decodes every frame with wipcar.dbc, and a
# Python CRC-8/SAE-J1850 checks the E2E fields and the faults' frames
# (tests/python/sim_candump_decode.py); then python-can joins the real-time binary over socketcand
# (tests/python/sim_socketcand_client.py). The Rust tests of the crate (frames, faults, determinism,
# the 10 s real-time TCP run) run in the nextest step.
set -euo pipefail
cd "$(dirname "$0")/../.."
. tests/ci-profile.sh
PY=${WIPCAR_PYTHON:-.venv/bin/python}
"$PY" -c 'import can, cantools' || { echo "50-sim: python-can/cantools missing in $PY" >&2; exit 1; }
cargo build -p wipcar-sim-ecu --bin wipcar-sim-ecu --locked --quiet --profile "$CI_PROFILE"
SIM="$CI_BIN_DIR/wipcar-sim-ecu"
[ -x "$SIM" ] || { echo "50-sim: $SIM was not built" >&2; exit 1; }
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
runs=()
for s in scenarios/paper.toml scenarios/faults-*.toml; do
  name=$(basename "$s" .toml)
  "$SIM" --fast --scenario "$s" --out "$OUT/$name" >/dev/null
  runs+=("$OUT/$name")
done
[ "${#runs[@]}" -ge 8 ] || { echo "50-sim: expected the paper and 7 fault scenarios, got ${#runs[@]}" >&2; exit 1; }
timeout 600 "$PY" tests/python/sim_candump_decode.py dbc/wipcar.dbc "${runs[@]}"
# can-utils' own frame parser (log2long uses parse_canframe like canplayer, which needs AF_CAN)
# reads every line of every log: it stops with status 1 on the first line it refuses.
command -v log2long >/dev/null || { echo "50-sim: log2long missing (apt package can-utils)" >&2; exit 1; }
for r in "${runs[@]}"; do
  lines=$(wc -l <"$r/can.log")
  parsed=$(log2long <"$r/can.log" | wc -l) || { echo "50-sim: log2long refused $r/can.log" >&2; exit 1; }
  [ "$lines" -gt 0 ] && [ "$parsed" -eq "$lines" ] || { echo "50-sim: log2long read $parsed of $lines lines of $r/can.log" >&2; exit 1; }
done
echo "50-sim: can-utils log2long read every line of ${#runs[@]} logs"
# Determinism of the binary: the same scenario and seed give byte-identical logs; another seed not.
"$SIM" --fast --scenario scenarios/paper.toml --out "$OUT/paper-again" >/dev/null
cmp "$OUT/paper/can.log" "$OUT/paper-again/can.log"
cmp "$OUT/paper/truth.csv" "$OUT/paper-again/truth.csv"
"$SIM" --fast --scenario scenarios/paper.toml --seed 2 --out "$OUT/paper-seed2" >/dev/null
if cmp -s "$OUT/paper/can.log" "$OUT/paper-seed2/can.log"; then
  echo "50-sim: --seed 2 gave the same can.log as seed 1" >&2; exit 1
fi
echo "50-sim: two --fast runs of paper.toml: identical can.log and truth.csv; --seed 2 differs"
# python-can's socketcand client joins the real-time binary, decodes its frames and commands a
# motor with an independent (Python) E2E implementation.
timeout 120 "$PY" tests/python/sim_socketcand_client.py "$SIM" dbc/wipcar.dbc scenarios/paper.toml
