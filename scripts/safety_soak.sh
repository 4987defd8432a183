#!/usr/bin/env bash
# The randomized safety test (tests/daemon/safety_random_test.cpp) as a soak: batches of fresh seeds,
# one after another, for MINUTES (default 30) of wall time, then the totals over every sequence.
#
#   scripts/safety_soak.sh [MINUTES] [BUILD_DIR]
#
# Env: HBEAM_SAFETY_STEPS (ops per sequence, default 40), SOAK_FIRST_SEED (default 1000),
# SOAK_BATCH (seeds per test run, default 10). Exits 1 when any sequence found a violation; the
# failing runs' output (seed, op sequence, hbeamd logs) is kept under $SOAK_DIR (default a temp dir).
set -euo pipefail

minutes="${1:-30}"
build="${2:-build}"
bin="$build/tests/test_daemon"
steps="${HBEAM_SAFETY_STEPS:-40}"
seed="${SOAK_FIRST_SEED:-1000}"
batch="${SOAK_BATCH:-10}"
out="${SOAK_DIR:-$(mktemp -d /tmp/hbeam-safety-soak.XXXXXX)}"
mkdir -p "$out"
[[ -x "$bin" ]] || { echo "safety_soak: $bin not built (cmake --build $build --target test_daemon hbeamd)" >&2; exit 2; }

end=$(( $(date +%s) + minutes * 60 ))
lines="$out/safety_lines.jsonl"
: > "$lines"
runs=0
failed_runs=0
started=$(date +%s)
while (( $(date +%s) < end )); do
  last=$(( seed + batch - 1 ))
  left=$(( end - $(date +%s) ))
  (( left > 5 )) || break
  log="$out/run-$seed-$last.log"
  # The test stops starting new sequences once its budget is spent, so a batch ends near the deadline.
  set +e
  HBEAM_SAFETY_SEEDS="$seed-$last" HBEAM_SAFETY_STEPS="$steps" HBEAM_SAFETY_BUDGET_S="$left" \
    timeout $(( left + 180 )) "$bin" --gtest_filter='SafetyRandom.*' > "$log" 2>&1
  rc=$?
  set -e
  runs=$(( runs + 1 ))
  grep '^SAFETY {' "$log" | sed 's/^SAFETY //' >> "$lines" || true
  if (( rc != 0 )); then
    failed_runs=$(( failed_runs + 1 ))
    echo "safety_soak: seeds $seed-$last FAILED (rc $rc), see $log" >&2
  else
    rm -f "$log"
  fi
  seed=$(( last + 1 ))
done
elapsed=$(( $(date +%s) - started ))

jq -s --arg steps_per_seq "$steps" --arg elapsed "$elapsed" --arg runs "$runs" --arg failed "$failed_runs" '{
  wall_s: ($elapsed | tonumber), test_runs: ($runs | tonumber), failed_runs: ($failed | tonumber),
  ops_per_sequence: ($steps_per_seq | tonumber),
  sequences: length,
  steps: (map(.steps) | add // 0),
  frames_checked: (map(.frames_checked) | add // 0),
  motion_frames: (map(.motion_frames) | add // 0),
  stops: (map(.stops) | add // 0),
  restarts: (map(.restarts) | add // 0),
  jobs_done: (map(.jobs_done) | add // 0),
  violations: (map(.violations) | add // 0),
  max_stop_ack_ms: (map(.max_stop_ack_ms) | max // 0),
  max_makespan_gap: (map(.max_makespan_gap) | max // 0),
  makespan_over_known_bug: (map(.makespan_over // 0) | add // 0),
  seeds: ((map(.seed) | min | tostring) + "-" + (map(.seed) | max | tostring))
}' "$lines" | tee "$out/totals.json"
echo "safety_soak: per-sequence lines in $lines"
(( failed_runs == 0 ))
