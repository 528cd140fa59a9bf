#!/usr/bin/env bash
# Benchmark (not a test): GET /api/v1/status throughput and latency under load, and what that
# load does to the control loop (overruns and cycle rate, read from /metrics before/after),
# compared with an equally long idle window.
#
# Usage: tests/interop/http_bench.sh BASE_URL [SECONDS=10] [CONNECTIONS=8]
#   env HEXD_TOKEN   bearer token if the server has http.token set
# Needs: wrk (apt-get install -y wrk), curl, and a running `hexd serve --sim` at BASE_URL.
# Ends with one `summary:` line (requests/s, latency p50/p99, overruns idle vs. load); exits 1
# if wrk saw socket errors or non-2xx answers.
set -euo pipefail
BASE_URL=${1:?usage: $0 BASE_URL [SECONDS] [CONNECTIONS]}
SECS=${2:-10}
CONNS=${3:-8}
THREADS=$(( CONNS < 2 ? CONNS : 2 ))  # wrk needs connections >= threads
command -v wrk >/dev/null || { echo "wrk not found (apt-get install -y wrk)" >&2; exit 1; }
auth=()
[ -n "${HEXD_TOKEN:-}" ] && auth=(-H "Authorization: Bearer $HEXD_TOKEN")

metric() { # name -> value from /metrics
  local text v
  text=$(curl -fsS --max-time 5 "${auth[@]}" "$BASE_URL/metrics")
  v=$(awk -v n="$1" '$1 == n { print $2 }' <<<"$text")
  [ -n "$v" ] || { echo "metric $1 not in $BASE_URL/metrics" >&2; exit 1; }
  echo "$v"
}
window() { # label command... : run, report overruns and cycles during it
  local label=$1; shift
  local o0 c0 t0 o1 c1 t1
  o0=$(metric hexd_loop_overruns_total); c0=$(metric hexd_loop_cycles_total); t0=$(date +%s.%N)
  "$@"
  o1=$(metric hexd_loop_overruns_total); c1=$(metric hexd_loop_cycles_total); t1=$(date +%s.%N)
  awk -v l="$label" -v o0="$o0" -v o1="$o1" -v c0="$c0" -v c1="$c1" -v t0="$t0" -v t1="$t1" \
    'BEGIN { printf "%-6s loop: %d overruns in %d cycles (%.1f cycles/s over %.1f s)\n", l, o1-o0, c1-c0, (c1-c0)/(t1-t0), t1-t0 }'
  overruns=$((o1 - o0))
}

echo "== loop rate $(metric hexd_loop_rate_hz) Hz"
echo "== idle ${SECS}s"
window idle sleep "$SECS"
idle_overruns=$overruns
echo "== wrk: ${CONNS} connections, ${THREADS} threads, ${SECS}s, GET /api/v1/status"
wrk_out=$(mktemp)
trap 'rm -f "$wrk_out"' EXIT
run_wrk() { wrk -t"$THREADS" -c"$CONNS" -d"${SECS}s" --latency "${auth[@]}" "$BASE_URL/api/v1/status" >"$wrk_out"; }
window load run_wrk
load_overruns=$overruns
cat "$wrk_out"
if grep -qE 'Socket errors|Non-2xx' "$wrk_out"; then
  echo "wrk saw errors or non-2xx answers" >&2
  exit 1
fi
rps=$(awk '/^Requests\/sec:/ { print $2 }' "$wrk_out")
p50=$(awk '$1 == "50%" { print $2 }' "$wrk_out")
p99=$(awk '$1 == "99%" { print $2 }' "$wrk_out")
echo "summary: ${rps} req/s, latency p50 ${p50} p99 ${p99}, loop overruns idle ${idle_overruns} load ${load_overruns} (${SECS} s each)"
