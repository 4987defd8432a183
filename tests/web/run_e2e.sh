#!/usr/bin/env bash
# Runs the browser e2e check (e2e.mjs) against a server it starts and stops itself, all on loopback.
#
#   run_e2e.sh fake   FAKE_BIN   WEB_DIR SCREENSHOT   # tests/web/fake_cell_server.cpp (no daemon needed)
#   run_e2e.sh daemon HBEAMD_BIN WEB_DIR SCREENSHOT   # hbeamd --emulate; an 8-plate job starts over the
#                                                     # status port once the page is connected
#
# Every wait is bounded; the server is killed (by its pid) on exit whatever happens.
set -euo pipefail
mode=${1:?mode: fake or daemon}; bin=${2:?server binary}; web=${3:?web dir}; shot=${4:?screenshot path}
here=$(cd "$(dirname "$0")" && pwd)
work=$(mktemp -d "${TMPDIR:-/tmp}/hbeam-e2e.XXXXXX")
log="$work/server.log"
pid=""
cleanup() {
  if [[ -n "$pid" ]] && kill -0 "$pid" 2>/dev/null; then
    kill -TERM "$pid" 2>/dev/null || true
    for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$pid" 2>/dev/null || true
  fi
  rm -rf "$work"
}
trap cleanup EXIT

# Waits up to 20 s for a regex in the server's log; prints the first match.
wait_log() {
  for _ in $(seq 200); do
    if m=$(grep -oE "$1" "$log" 2>/dev/null | head -n1) && [[ -n "$m" ]]; then echo "$m"; return 0; fi
    kill -0 "$pid" 2>/dev/null || { echo "run_e2e: server exited:" >&2; cat "$log" >&2; return 1; }
    sleep 0.1
  done
  echo "run_e2e: '$1' not in the server log after 20 s:" >&2; cat "$log" >&2; return 1
}

case "$mode" in
  fake)
    "$bin" --web "$web" --port 0 --time-scale 20 --plates 6 --seconds 300 >"$log" 2>&1 &
    pid=$!
    url=$(wait_log 'http://127\.0\.0\.1:[0-9]+/')
    ;;
  daemon)
    "$bin" --emulate --time-scale 10 --status-port 0 --twin-port 0 --web-port 0 --web-root "$web" \
      --db "$work/record.db" --token-file "$work/token" >"$log" 2>&1 &
    pid=$!
    web_ep=$(wait_log 'web on [0-9.]+:[0-9]+' | sed 's/^web on //')
    status_port=$(wait_log 'status on [0-9.]+:[0-9]+' | sed 's/.*://')
    url="http://$web_ep/"
    ;;
  *) echo "run_e2e: unknown mode '$mode' (fake or daemon)" >&2; exit 2 ;;
esac

echo "run_e2e: page at $url"
if [[ "$mode" == fake ]]; then
  node "$here/e2e.mjs" "$url" "$shot" 120
  exit
fi

# hbeamd: the job starts once the page is connected (hbeam_web_clients 1 in /metrics), so the browser
# sees it from its first step whatever the browser's start-up time.
node "$here/e2e.mjs" "$url" "$shot" 120 &
node_pid=$!
web_host=${web_ep%:*}; web_port=${web_ep##*:}
connected=""
for _ in $(seq 600); do
  if exec 4<>"/dev/tcp/$web_host/$web_port" 2>/dev/null; then
    printf 'GET /metrics HTTP/1.1\r\nHost: %s\r\nConnection: close\r\n\r\n' "$web_ep" >&4
    metrics=$(timeout 5 cat <&4 || true)
    if grep -q '^hbeam_web_clients [1-9]' <<<"$metrics"; then connected=1; fi
    exec 4>&-
  fi
  [[ -n "$connected" ]] && break
  kill -0 "$node_pid" 2>/dev/null || break
  sleep 0.1
done
[[ -n "$connected" ]] || { echo "run_e2e: the page never connected to /ws" >&2; wait "$node_pid" || true; exit 1; }
# Start an 8-plate job over the status port (JSON lines, with the control token).
token=$(cat "$work/token")
exec 3<>"/dev/tcp/127.0.0.1/$status_port"
printf '{"cmd":"job.start","count":8,"seed":7,"token":"%s"}\n' "$token" >&3
IFS= read -r -t 10 reply <&3 || { echo "run_e2e: no reply to job.start" >&2; exit 1; }
exec 3>&-
[[ "$reply" == *'"ok":true'* ]] || { echo "run_e2e: job.start refused: $reply" >&2; exit 1; }
echo "run_e2e: job started"
wait "$node_pid"
