#!/usr/bin/env bash
# make demo: hbeamd with its five emulated stations at 20x, one 8-plate job run with hbeamctl --wait,
# the result against the lower bound, the fixed policy and the daemon's own prediction, then SIGTERM.
# Usage: scripts/demo.sh [BUILD_DIR]   (run from anywhere; needs the binaries built)
set -euo pipefail

root=$(cd "$(dirname "$0")/.." && pwd)
build=${1:-build}
case $build in /*) ;; *) build=$root/$build ;; esac
bin=$build/bin
scale=20
job_file=$root/examples/sample_jobs.json  # its first job has 8 plates

for b in hbeamd hbeamctl hbeam-eval; do
  [ -x "$bin/$b" ] || { echo "demo: $bin/$b is missing (run make build first)" >&2; exit 1; }
done

state=$(mktemp -d "${TMPDIR:-/tmp}/hbeam-demo.XXXXXX")
pid=
cleanup() {
  if [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null; then kill -KILL "$pid" 2>/dev/null || true; fi
  rm -rf "$state"
}
trap cleanup EXIT

model_args=()
if [ -f "$root/models/rmappo.hbm" ]; then
  model_args=(--model "$root/models/rmappo.hbm")
  echo "demo: controller: the shipped model models/rmappo.hbm (the daemon falls back to the planner if it cannot use it)"
else
  echo "demo: no models/rmappo.hbm in this checkout: the planner decides (train one with hbeam-train)"
fi

echo "demo: starting hbeamd --emulate at time scale $scale, state in $state"
"$bin/hbeamd" --emulate --time-scale "$scale" --status-port 0 --twin-port 0 --web-port 0 \
  --db "$state/hbeam.db" --token-file "$state/hbeam.token" "${model_args[@]}" >"$state/hbeamd.log" 2>&1 &
pid=$!

# The daemon logs the ports it bound (ephemeral here, so the demo never clashes with a running service).
port=
for _ in $(seq 1 200); do
  port=$(sed -n 's/.*status on [0-9.]*:\([0-9]*\).*/\1/p' "$state/hbeamd.log" | head -n 1)
  [ -n "$port" ] && break
  kill -0 "$pid" 2>/dev/null || { cat "$state/hbeamd.log" >&2; echo "demo: hbeamd exited" >&2; exit 1; }
  sleep 0.1
done
[ -n "$port" ] || { cat "$state/hbeamd.log" >&2; echo "demo: hbeamd did not report its port" >&2; exit 1; }
ctl=("$bin/hbeamctl" --port "$port" --token-file "$state/hbeam.token")
web=$(sed -n 's/.*web on [0-9.]*:\([0-9]*\).*/\1/p' "$state/hbeamd.log" | head -n 1)
[ -n "$web" ] && echo "demo: the web twin is at http://127.0.0.1:$web/ while the job runs"
echo "demo: hbeamd is up: status port $port; controller $(sed -n 's/.*controller \([a-z0-9_-]*\), record.*/\1/p' "$state/hbeamd.log" | head -n 1)"

# The stations come up over loopback TCP and are brought to OPERATIONAL.
for _ in $(seq 1 200); do
  n=$("${ctl[@]}" status --json 2>/dev/null | grep -o '"state":"OPERATIONAL"' | wc -l || true)
  [ "$n" -ge 5 ] && break
  sleep 0.1
done
[ "$n" -ge 5 ] || { echo "demo: the stations did not become OPERATIONAL" >&2; exit 1; }

echo
echo "demo: hbeamctl job start --job examples/sample_jobs.json --wait"
"${ctl[@]}" job start --job "$job_file" --wait | tee "$state/result.txt"
echo
"${ctl[@]}" status | sed -n '/^robot/,/^$/p;/^latency/,/whole step/p'
echo
"${ctl[@]}" history

# The fixed policy and the planner on the same job, in the simulator (the 8-plate row is this job).
fixed=$("$bin/hbeam-eval" --policy fixed --job "$job_file" | awk '$1 == 8 { print $4 }')
makespan=$(awk '$1 == "makespan" { print $2 }' "$state/result.txt")
lb=$(awk '$1 == "LB" { print $2 }' "$state/result.txt")
predicted=$(awk '$1 == "predicted" { print $2 }' "$state/result.txt")
echo
echo "demo: result of the 8-plate job"
awk -v m="$makespan" -v lb="$lb" -v f="$fixed" -v p="$predicted" 'BEGIN {
  printf "  makespan %d steps (%.1f s of cell time)\n", m, m / 10
  printf "  against LB %d steps:           %.3f x LB\n", lb, m / lb
  if (f > 0) printf "  against the fixed policy %d:  %.3f x fixed (%+.1f%%)\n", f, m / f, 100 * (m - f) / f
  if (p > 0) printf "  predicted %d, actual %d:       %+.2f%%\n", p, m, 100 * (m - p) / p
}'

echo
echo "demo: stopping hbeamd with SIGTERM"
kill -TERM "$pid"
for _ in $(seq 1 200); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
code=0
wait "$pid" || code=$?
pid=
if [ "$code" -ne 0 ]; then
  tail -n 20 "$state/hbeamd.log" >&2
  echo "demo: hbeamd exited with $code" >&2
  exit 1
fi
echo "demo: hbeamd exited 0 (stations left SAFE, record flushed)"
