#!/usr/bin/env bash
# CI stage (reliability issue): the test suite under ASan+UBSan, the fuzzers, and the suite under TSan.
#
#   scripts/ci_sanitizers.sh [asan|fuzz|tsan|all] [FUZZ_SECONDS]
#
# asan: clang build of every library, test and fuzz harness with ASan+UBSan (and fuzzer coverage
#       instrumentation), then ctest. fuzz: each libFuzzer harness of that build for FUZZ_SECONDS
#       (default 60) from a copy of its seed corpus; any crash, leak, sanitizer report or timeout fails.
# tsan: gcc build with TSan, then ctest. The browser tests are left out (the sanitizers check the C++;
# the browser check runs in `make test`). Build trees: build-asan, build-tsan (ignored by git).
set -euo pipefail
cd "$(dirname "$0")/.."
stage="${1:-all}"
fuzz_seconds="${2:-60}"
jobs="$(nproc)"
# Optimised a little (sanitized -O3 builds are slow to compile and gain little).
common=(-G Ninja -DCMAKE_BUILD_TYPE=Release "-DCMAKE_CXX_FLAGS_RELEASE=-O1 -g1" -DHBEAM_BUILD_BENCHMARKS=OFF)
exclude='^web_|^RuntimeAllocation\.|^Trainer\.(ShortTraining|Imitation)|FiftyStatusClients'

elapsed() { echo "ci_sanitizers: $1 took $(( $(date +%s) - $2 )) s"; }

run_asan() {
  local t0; t0=$(date +%s)
  CC=clang CXX=clang++ cmake -S . -B build-asan "${common[@]}" -DHBEAM_BUILD_FUZZERS=ON >/dev/null
  cmake --build build-asan -j "$jobs"
  elapsed "asan build" "$t0"; t0=$(date +%s)
  ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
    ctest --test-dir build-asan --output-on-failure -j "$jobs" --timeout 600 -E "$exclude"
  elapsed "asan tests" "$t0"
}

run_fuzz() {
  local t0; t0=$(date +%s)
  [ -x build-asan/bin/frame_decoder_fuzzer ] || { echo "ci_sanitizers: run the asan stage first" >&2; exit 2; }
  local work; work="$(mktemp -d)"
  trap 'rm -rf "$work"' RETURN
  local pairs=(frame_decoder_fuzzer:protocol/fuzz/corpus
               job_file_fuzzer:sim/fuzz/corpus_jobs
               cell_params_fuzzer:sim/fuzz/corpus_cell
               config_fuzzer:daemon/fuzz/corpus_config
               control_request_fuzzer:daemon/fuzz/corpus_control)
  local pids=() names=()
  for pair in "${pairs[@]}"; do
    local name="${pair%%:*}" corpus="${pair#*:}"
    mkdir -p "$work/$name/corpus" "$work/$name/artifacts"
    cp -r "$corpus/." "$work/$name/corpus/"
    # Both cores: the harnesses run side by side; each log is printed if it fails.
    ASAN_OPTIONS=detect_leaks=1 UBSAN_OPTIONS=halt_on_error=1 \
      "build-asan/bin/$name" -max_total_time="$fuzz_seconds" -timeout=10 -rss_limit_mb=2048 \
      -artifact_prefix="$work/$name/artifacts/" -print_final_stats=1 "$work/$name/corpus" \
      >"$work/$name/log" 2>&1 &
    pids+=($!); names+=("$name")
    if [ "${#pids[@]}" -ge "$jobs" ]; then
      wait_fuzzer "${pids[0]}" "${names[0]}" "$work"; pids=("${pids[@]:1}"); names=("${names[@]:1}")
    fi
  done
  for i in "${!pids[@]}"; do wait_fuzzer "${pids[$i]}" "${names[$i]}" "$work"; done
  elapsed "fuzzing" "$t0"
}

wait_fuzzer() {
  local pid="$1" name="$2" work="$3"
  if ! wait "$pid"; then
    echo "ci_sanitizers: $name found a problem:" >&2
    tail -n 60 "$work/$name/log" >&2
    ls -l "$work/$name/artifacts" >&2
    exit 1
  fi
  local runs; runs="$(grep -o 'stat::number_of_executed_units: [0-9]*' "$work/$name/log" | grep -o '[0-9]*$' || echo '?')"
  echo "ci_sanitizers: $name: $runs executions, no finding"
}

run_tsan() {
  local t0; t0=$(date +%s)
  CC=gcc CXX=g++ cmake -S . -B build-tsan "${common[@]}" -DHBEAM_SANITIZE=thread >/dev/null
  cmake --build build-tsan -j "$jobs"
  elapsed "tsan build" "$t0"; t0=$(date +%s)
  TSAN_OPTIONS=halt_on_error=1:second_deadlock_stack=1 \
    ctest --test-dir build-tsan --output-on-failure -j "$jobs" --timeout 900 -E "$exclude"
  elapsed "tsan tests" "$t0"
}

case "$stage" in
  asan) run_asan ;;
  fuzz) run_fuzz ;;
  tsan) run_tsan ;;
  all) run_asan; run_fuzz; run_tsan ;;
  *) echo "usage: scripts/ci_sanitizers.sh [asan|fuzz|tsan|all] [FUZZ_SECONDS]" >&2; exit 2 ;;
esac
