#!/usr/bin/env bash
# Stage 20, wipcar-dbc: cross-check against cantools (every message of dbc/wipcar.dbc and of the
# fixtures: same bytes, same values, random payloads, range limits, E2E CRC), the E2E profiles
# against autosar-e2e and cantools, then the speed
# bench in check mode (criterion under `cargo test` runs each benchmark once; the cantools timing
# script in --quick mode). Figures are not asserted here: bash bench/dbc.sh measures them.
set -euo pipefail
cd "$(dirname "$0")/../.."
. tests/ci-profile.sh
PY=${WIPCAR_PYTHON:?20-dbc: WIPCAR_PYTHON is not set (tests/run-all.sh sets it to the venv python)}
"$PY" -c 'import cantools' || { echo "20-dbc: cantools missing in $PY" >&2; exit 1; }
"$PY" -c "import cantools; cantools.database.load_file('dbc/wipcar.dbc', strict=True)"
"$PY" -c "import cantools; cantools.database.load_file('dbc/sim.dbc', strict=True)"
cargo build -p wipcar-dbc --example dbc_json --locked --quiet --profile "$CI_PROFILE"
BIN="$CI_BIN_DIR/examples/dbc_json"
[ -x "$BIN" ] || { echo "20-dbc: $BIN was not built" >&2; exit 1; }
timeout 600 "$PY" tests/python/dbc_crosscheck.py --bin "$BIN" --cases 100
# The E2E profiles (AUTOSAR Profile 1 variants 1A/1B/1C, Profile 5) against autosar-e2e and
# cantools' autosar.end_to_end, on random frames of dbc/fixtures/e2e_profiles.dbc.
"$PY" -c 'import e2e.p01, e2e.p05' || { echo "20-dbc: autosar-e2e missing in $PY" >&2; exit 1; }
timeout 300 "$PY" tests/python/e2e_profiles_crosscheck.py --bin "$BIN" --cases 300
# The bench in check mode (criterion runs each benchmark once under `cargo test`), in the ci
# profile's build like everything else in CI.
cargo test -p wipcar-dbc --bench decode --locked --quiet --profile "$CI_PROFILE"
"$PY" tests/python/dbc_bench.py --quick
