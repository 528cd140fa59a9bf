#!/usr/bin/env bash
# Property-based API conformance: schemathesis generates requests (valid and invalid) from the
# committed api/openapi.yaml and checks every response against it (status codes, content types,
# response schemas, no 5xx, invalid data rejected, wrong methods give 405 with Allow, ...).
#
# Usage: tests/interop/schemathesis.sh BASE_URL        e.g. http://127.0.0.1:PORT
#   env HEXD_TOKEN        the server's http.token (required: the spec declares bearer auth, and
#                         schemathesis checks that requests without/with a wrong token get 401)
#   env ST_MAX_EXAMPLES   examples per operation (default 30)
#   env ST_SEED           hypothesis seed (default 1, reproducible: no example database either)
# Needs: schemathesis in .venv (tests/interop/requirements.txt) and a running
# `hexd serve --sim` at BASE_URL.
#
# GET /api/v1/telemetry is an endless SSE stream, so it is excluded here (its rate_hz
# validation and events are covered by tests/http_api.rs). Command routes really move the
# simulated robot; the supervisor's 409 refusals are documented responses, so they pass.
set -euo pipefail
cd "$(dirname "$0")/../.."
BASE_URL=${1:?usage: $0 BASE_URL}
ST=.venv/bin/schemathesis
[ -x "$ST" ] || { echo "schemathesis not installed in .venv" >&2; exit 1; }

args=(
  run api/openapi.yaml
  --url "$BASE_URL"
  --max-examples "${ST_MAX_EXAMPLES:-30}"
  --seed "${ST_SEED:-1}"
  --exclude-path /api/v1/telemetry
  --request-timeout 10
  --generation-database none
  --workers 1
  --no-color
)
if [ -z "${HEXD_TOKEN:-}" ]; then
  echo "set HEXD_TOKEN to the server's http.token (the spec requires bearer auth)" >&2
  exit 2
fi
args+=(--header "Authorization: Bearer $HEXD_TOKEN")
exec "$ST" "${args[@]}"
