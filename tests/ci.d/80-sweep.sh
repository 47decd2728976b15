#!/usr/bin/env bash
# The Monte-Carlo sweep at scale (issue: validation at scale):
#  - scripts/ray-sweep.py against a local Ray cluster (`ray start --head`, token authentication,
#    in a network namespace of its own with only loopback: Ray's services bind every interface)
#    gives cases.csv and summary.json byte for byte as one process, and refuses an unreachable
#    address with one line;
#  - deploy/sweep-job.yaml's container command, run for every JOB_COMPLETION_INDEX, merges into
#    exactly what one process writes (tests/python/sweep_k8s_job.py);
#  - a 1- and a 2-job run of the same sweep are byte-identical; their wall times are printed as
#    figures (a benchmark: nothing is asserted on them);
#  - scripts/sweep-breakdown.py agrees with the sweep's summary.json.
set -euo pipefail
cd "$(dirname "$0")/../.."
. tests/ci-profile.sh
cargo build --locked -q --profile "$CI_PROFILE" -p wipcar-gateway
BIN=$(cd "$CI_BIN_DIR" && pwd)/wipcar-gateway
PY=${WIPCAR_PYTHON:-python3}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

echo "-- the Kubernetes Indexed Job's command, every index, merged"
"$PY" tests/python/sweep_k8s_job.py deploy/sweep-job.yaml "$BIN"

echo "-- one process, 1 and 2 jobs (40 cases x 3 controllers, 30 s each)"
for j in 1 2; do
    start=$(date +%s%N)
    "$BIN" study sweep --cases 40 --seed 7 --jobs "$j" --quiet --out "$work/j$j" >"$work/j$j.txt"
    end=$(date +%s%N)
    echo "   --jobs $j: $(( (end - start) / 1000000 )) ms wall"
done
cmp "$work/j1/cases.csv" "$work/j2/cases.csv"
cmp "$work/j1/summary.json" "$work/j2/summary.json"
cat "$work/j2.txt" | head -6
"$PY" tests/python/sweep_breakdown_check.py "$work/j1"

echo "-- scripts/ray-sweep.py on a local Ray cluster (4 shards) against one process"
RAY_BIN=$(dirname "$PY")/ray
[ -x "$RAY_BIN" ] || { echo "ray is not installed in the venv (tests/python/requirements.txt)"; exit 1; }
cat >"$work/ray.sh" <<RAY
set -euo pipefail
ip link set lo up
export RAY_AUTH_TOKEN=\$("$PY" -c 'import secrets; print(secrets.token_hex(16))')
export RAY_USAGE_STATS_ENABLED=0
port=\$("$PY" -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
"$RAY_BIN" start --head --node-ip-address=127.0.0.1 --port="\$port" --num-cpus=2 \
    --include-dashboard=false --disable-usage-stats >"$work/ray-start.log" 2>&1 \
    || { cat "$work/ray-start.log"; exit 1; }
trap '"$RAY_BIN" stop --force >/dev/null 2>&1 || true' EXIT
"$PY" scripts/ray-sweep.py --address "127.0.0.1:\$port" --cases 40 --seed 7 --shards 4 \
    --binary "$BIN" --out "$work/ray" 2>"$work/ray-err.log" || { cat "$work/ray-err.log"; exit 1; }
cmp "$work/j1/cases.csv" "$work/ray/cases.csv"
cmp "$work/j1/summary.json" "$work/ray/summary.json"
echo "   ray-sweep.py: cases.csv and summary.json identical to one process"
# An address nobody listens on: one line, non-zero, nothing merged.
closed=\$("$PY" -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
if "$PY" scripts/ray-sweep.py --address "127.0.0.1:\$closed" --cases 4 --seed 1 --binary "$BIN" \
    --out "$work/unreachable" 2>"$work/unreachable.err"; then
    echo "ray-sweep.py accepted an unreachable address"; exit 1
fi
[ "\$(wc -l <"$work/unreachable.err")" -eq 1 ] || { cat "$work/unreachable.err"; exit 1; }
grep -q "cannot reach the Ray head" "$work/unreachable.err"
[ ! -e "$work/unreachable/cases.csv" ]
echo "   unreachable address: \$(cat "$work/unreachable.err")"
RAY
unshare --net bash "$work/ray.sh"
echo "80-sweep: ok"
