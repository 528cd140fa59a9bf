#!/usr/bin/env bash
# Benchmark (not a test): GET /api/v1/status throughput and latency under load, and what that
# load does to the control loop (overruns and cycle rate, read from /metrics before/after),
# compared with an equally long idle window.
#
# Usage: tests/interop/http_bench.sh BASE_URL [SECONDS=10] [CONNECTIONS=8]
#   env HEXD_TOKEN   bearer token if the server has http.token set
# Needs: wrk (apt-get install -y wrk), curl, and a running `hexd serve --sim` at BASE_URL.
set -euo pipefail
BASE_URL=${1:?usage: $0 BASE_URL [SECONDS] [CONNECTIONS]}
SECS=${2:-10}
CONNS=${3:-8}
THREADS=$(( CONNS < 2 ? CONNS : 2 ))  # wrk needs connections >= threads
auth=()
[ -n "${HEXD_TOKEN:-}" ] && auth=(-H "Authorization: Bearer $HEXD_TOKEN")

metric() { # name -> value from /metrics
  local text
  text=$(curl -fsS "${auth[@]}" "$BASE_URL/metrics")
  awk -v n="$1" '$1 == n { print $2 }' <<<"$text"
}
window() { # label command... : run, report overruns and cycles during it
  local label=$1; shift
  local o0 c0 t0 o1 c1 t1
  o0=$(metric hexd_loop_overruns_total); c0=$(metric hexd_loop_cycles_total); t0=$(date +%s.%N)
  "$@"
  o1=$(metric hexd_loop_overruns_total); c1=$(metric hexd_loop_cycles_total); t1=$(date +%s.%N)
  awk -v l="$label" -v o0="$o0" -v o1="$o1" -v c0="$c0" -v c1="$c1" -v t0="$t0" -v t1="$t1" \
    'BEGIN { printf "%-6s loop: %d overruns in %d cycles (%.1f cycles/s over %.1f s)\n", l, o1-o0, c1-c0, (c1-c0)/(t1-t0), t1-t0 }'
}

echo "== idle ${SECS}s"
window idle sleep "$SECS"
echo "== wrk: ${CONNS} connections, ${THREADS} threads, ${SECS}s, GET /api/v1/status"
wrk_out=$(mktemp)
window load sh -c "wrk -t$THREADS -c$CONNS -d${SECS}s --latency ${HEXD_TOKEN:+-H 'Authorization: Bearer $HEXD_TOKEN'} '$BASE_URL/api/v1/status' > '$wrk_out'"
cat "$wrk_out"
rm -f "$wrk_out"
