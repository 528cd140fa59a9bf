#!/usr/bin/env bash
# Interop tests: real peers against a real hexd on 127.0.0.1 with free ports.
# Needs target/release/hexd (built by `cargo test --release` or `cargo build --release`) and the
# venv from .ci/run. Every server is killed on exit; every wait is bounded.
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=.venv/bin/python
HEXD=target/release/hexd
[ -x "$HEXD" ] || cargo build --release
tmp=$(mktemp -d)
pids=()
cleanup() {
  for p in "${pids[@]:-}"; do [ -n "$p" ] && kill "$p" 2>/dev/null || true; done
  wait 2>/dev/null || true
  rm -rf "$tmp"
}
trap cleanup EXIT

free_port() { "$PY" -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }
free_udp_port() { "$PY" -c 'import socket; s=socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }

wait_tcp() { # host port seconds
  "$PY" - "$1" "$2" "$3" <<'PYEOF'
import socket, sys, time
host, port, limit = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
deadline = time.time() + limit
while time.time() < deadline:
    try:
        socket.create_connection((host, port), timeout=0.5).close(); sys.exit(0)
    except OSError:
        time.sleep(0.1)
sys.exit(f"nothing listening on {host}:{port} after {limit}s")
PYEOF
}


# ---- CAN: python-can socketcand + cantools against hexd sim-drive ----
if [ -f tests/interop/can_interop.py ]; then
  port=$(free_port)
  "$HEXD" sim-drive --config config/xrhex.toml --listen "127.0.0.1:$port" >"$tmp/sim-drive.log" 2>&1 &
  pids+=($!)
  wait_tcp 127.0.0.1 "$port" 20
  echo "-- can_interop.py (python-can socketcand + cantools)"
  timeout 60 "$PY" tests/interop/can_interop.py --port "$port" --dbc tests/data/odrive-cansimple-0.6.10.dbc \
    || { cat "$tmp/sim-drive.log"; exit 1; }
fi

# ---- hexd serve --sim for MAVLink and HTTP peers ----
http_port=$(free_port)
mav_port=$(free_udp_port)
cp config/xrhex.toml "$tmp/serve.toml"

start_serve() {
  "$HEXD" serve --sim --config "$tmp/serve.toml" \
    --http-listen "127.0.0.1:$http_port" --mavlink-listen "127.0.0.1:$mav_port" >>"$tmp/serve.log" 2>&1 &
  serve_pid=$!
  pids+=($serve_pid)
  wait_tcp 127.0.0.1 "$http_port" 30
}
stop_serve() { kill "$serve_pid" 2>/dev/null || true; wait "$serve_pid" 2>/dev/null || true; }

if [ -f tests/interop/mavlink_interop.py ]; then
  start_serve
  echo "-- mavlink_interop.py (pymavlink ground station)"
  timeout 120 "$PY" tests/interop/mavlink_interop.py --mavlink-port "$mav_port" \
    || { tail -50 "$tmp/serve.log"; exit 1; }
  stop_serve
fi

if [ -f tests/interop/schemathesis.sh ]; then
  start_serve
  echo "-- schemathesis against api/openapi.yaml"
  timeout 600 tests/interop/schemathesis.sh "http://127.0.0.1:$http_port" \
    || { tail -50 "$tmp/serve.log"; exit 1; }
  stop_serve
fi
echo "interop: all passed"
