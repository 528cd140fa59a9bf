#!/usr/bin/env bash
# Interop tests: real peers against a real hexd on 127.0.0.1 with free ports.
#   1. CAN: python-can (socketcand) + cantools with the vendor DBC against `hexd sim-drive`
#   2. Remote bus: `hexd serve` with `can.interface = "socketcand://…"` driving `hexd sim-drive`
#      (reactive stand on a 19° slope through two TCP hops), python-can + cantools monitoring
#   3. MAVLink: pymavlink as a ground station against `hexd serve --sim`
#   3b. MAVProxy (stock, with api/mavproxy/hexdmodes.py) as a ground station: modes by name,
#      arm, speed, parameters over MAVFTP, telemetry flags, per-motor STATUSTEXT
#   3c. MAVSDK (pip `mavsdk`, the native binding) as a ground station: every stock action
#      (arm, disarm, hold, kill, terminate, land, return to launch, takeoff, goto, mission,
#      offboard, set speed) from a stand and from a walk, telemetry against /status
#   3d. IMU: `serve --sim --imu-stream` relayed into `imu.source = "mavlink:udp:…"`: ATTITUDE at
#      >= 10 Hz within 2° of the simulator's IMU, the lost-IMU warning within 0.5 s of its stop
#   4. MAVLink signing: the same script's --signing-key mode against a serve with
#      `mavlink.signing_key` set
#   5. HTTP: schemathesis against a serve with `http.token` set (api/openapi.yaml)
#   6. Dashboard: headless Chromium (CDP) on `GET /` of a serve with `http.token`: token field,
#      live plots, arm/stand/reactive stand, pad, pause/resume; screenshot to
#      target/ci-artifacts/dashboard.png
#   7. Recording: `hexd serve --sim --record FILE` driven over HTTP and MAVLink, the MCAP file
#      read back with the Python `mcap` reader (channels, schemas, counts, times)
#   8. Load target: load_target.py opens 1,000 idle HTTP sockets and floods 20 k MAVLink
#      datagrams at once against `hexd serve --sim` (http.max_connections = 2048, soft
#      RLIMIT_NOFILE raised to the hard limit): /status p99 < 50 ms, overruns no worse than idle
# Needs target/release/hexd (built by `cargo test --release` or `cargo build --release`), the
# venv from .ci/run and, for step 6, Chromium (`apt-get install chromium`; .ci/run does). Every server is stopped on exit (TERM, then KILL after a bounded wait); every
# step and every wait is bounded.
#   env ST_MAX_EXAMPLES   schemathesis examples per operation (default here 200)
#   env HEXD_INTEROP_ONLY  run only these steps: their numbers, space or comma separated
#                          (e.g. "3 3b 3c"); unset runs every step
#   env HEXD_INTEROP_SKIP  leave these steps out (the same form)
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=.venv/bin/python
HEXD=target/release/hexd
[ -x "$PY" ] || { echo "no $PY: create the venv from tests/interop/requirements.txt" >&2; exit 1; }
[ -x "$HEXD" ] || cargo build --release
tmp=$(mktemp -d)
pids=()
t_all=$SECONDS

stop_pid() { # pid: TERM, wait up to 20 s for the graceful shutdown (legs sit), then KILL
  local p=$1 i q rest=()
  for q in "${pids[@]:-}"; do [ "$q" = "$p" ] || rest+=("$q"); done
  pids=("${rest[@]:-}")
  kill "$p" 2>/dev/null || return 0
  for ((i = 0; i < 200; i++)); do
    kill -0 "$p" 2>/dev/null || { wait "$p" 2>/dev/null || true; return 0; }
    sleep 0.1
  done
  echo "pid $p did not stop within 20 s; killing it" >&2
  kill -9 "$p" 2>/dev/null || true
  wait "$p" 2>/dev/null || true
}
cleanup() {
  local p
  for p in "${pids[@]:-}"; do [ -n "$p" ] && stop_pid "$p"; done
  rm -rf "$tmp"
}
trap cleanup EXIT
trap 'exit 130' INT TERM  # so that the EXIT trap stops the servers on a signal too

free_port() { "$PY" -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }
free_udp_port() { "$PY" -c 'import socket; s=socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }

wait_tcp() { # pid host port seconds: until something listens, or the process is gone
  "$PY" - "$1" "$2" "$3" "$4" <<'PYEOF'
import os, socket, sys, time
pid, host, port, limit = int(sys.argv[1]), sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
def alive():
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False
deadline = time.monotonic() + limit
while time.monotonic() < deadline:
    if not alive():
        sys.exit(f"process {pid} exited before listening on {host}:{port}")
    try:
        socket.create_connection((host, port), timeout=0.5).close(); sys.exit(0)
    except OSError:
        time.sleep(0.1)
sys.exit(f"nothing listening on {host}:{port} after {limit}s")
PYEOF
}

# wanted N: the step numbered N is selected by HEXD_INTEROP_ONLY (every step when unset) and not
# left out by HEXD_INTEROP_SKIP.
wanted() {
  if [ -n "${HEXD_INTEROP_SKIP:-}" ] && [[ " ${HEXD_INTEROP_SKIP//,/ } " == *" $1 "* ]]; then
    return 1
  fi
  [ -z "${HEXD_INTEROP_ONLY:-}" ] || [[ " ${HEXD_INTEROP_ONLY//,/ } " == *" $1 "* ]]
}
step() { echo; echo "== $1"; t_step=$SECONDS; }
step_done() { echo "-- $1 passed in $((SECONDS - t_step)) s"; }

# A copy of config/xrhex.toml with the commented `# KEY = ...` line of a section replaced by
# `KEY = VALUE`; fails if the line is not there (so a changed default config cannot silently
# turn a test into one without signing or without auth).
config_with() { # out section key value
  "$PY" - config/xrhex.toml "$@" <<'PYEOF'
import re, sys
src, out, section, key, value = sys.argv[1:]
lines, cur, done = open(src).read().split("\n"), None, False
for i, line in enumerate(lines):
    m = re.match(r"\s*\[+\s*([^\]]+?)\s*\]", line)
    if m:
        cur = m.group(1)
    elif cur == section and not done and re.match(rf"\s*#\s*{re.escape(key)}\s*=", line):
        lines[i] = f"{key} = {value}"
        done = True
if not done:
    sys.exit(f"{src}: no commented `# {key} = ...` line in [{section}]")
open(out, "w").write("\n".join(lines))
PYEOF
  "$HEXD" check-config "$1" >/dev/null || { echo "generated config $1 is invalid" >&2; exit 1; }
}

# Log of the server for a failure message, and a check that it did not panic.
check_log() { # log
  if grep -q "panicked" "$1"; then
    echo "server panicked:" >&2; grep -A5 "panicked" "$1" >&2; exit 1
  fi
}
fail_with_log() { # log
  echo "---- last 60 lines of $1" >&2; tail -60 "$1" >&2; exit 1
}

# serve CONFIG NAME: start `hexd serve --sim` on fresh ports; sets serve_pid, http_port, mav_port
serve() {
  http_port=$(free_port)
  mav_port=$(free_udp_port)
  serve_log="$tmp/$2.log"
  "$HEXD" serve --sim --config "$1" \
    --http-listen "127.0.0.1:$http_port" --mavlink-listen "127.0.0.1:$mav_port" >"$serve_log" 2>&1 &
  serve_pid=$!
  pids+=("$serve_pid")
  wait_tcp "$serve_pid" 127.0.0.1 "$http_port" 30 || fail_with_log "$serve_log"
}
serve_done() { # the server must still be alive after its peer finished
  kill -0 "$serve_pid" 2>/dev/null || { echo "hexd serve died during the test" >&2; fail_with_log "$serve_log"; }
  stop_pid "$serve_pid"
  check_log "$serve_log"
}

# ---- 1. CAN: python-can socketcand + cantools against hexd sim-drive ----
if wanted 1; then
step "CAN: can_interop.py (python-can socketcand + cantools) against hexd sim-drive"
port=$(free_port)
# On the quasi-static plant: this step arms a drive on its FIRMWARE DEFAULT gains (vel_gain 1/6
# N·m/(turn/s), seven times hexd's), and the dynamic plant runs the simulated cascade once per
# 1 ms physics step, where that gain rings (h·K_v/J ≈ 1.4 at the leg) into
# VELOCITY_LIMIT_VIOLATION. A real ODrive runs it at 8 kHz. What this step checks is the wire.
sed 's/^plant = "dynamic"/plant = "quasi_static"/' config/xrhex.toml >"$tmp/quasi_static.toml"
"$HEXD" sim-drive --config "$tmp/quasi_static.toml" --listen "127.0.0.1:$port" >"$tmp/sim-drive.log" 2>&1 &
sim_pid=$!
pids+=("$sim_pid")
wait_tcp "$sim_pid" 127.0.0.1 "$port" 20 || fail_with_log "$tmp/sim-drive.log"
timeout 60 "$PY" tests/interop/can_interop.py --port "$port" --dbc tests/data/odrive-cansimple-0.6.10.dbc \
  || fail_with_log "$tmp/sim-drive.log"
kill -0 "$sim_pid" 2>/dev/null || fail_with_log "$tmp/sim-drive.log"
stop_pid "$sim_pid"
check_log "$tmp/sim-drive.log"
step_done CAN
fi

# ---- 2. Remote bus: hexd serve -> socketcand -> hexd sim-drive, python-can watching ----
if wanted 2; then
step "Remote bus: remote_bus.py (hexd serve over socketcand to hexd sim-drive, python-can monitor)"
can_port=$(free_port)
"$HEXD" sim-drive --config config/xrhex.toml --listen "127.0.0.1:$can_port" --terrain slope:19:0 \
  >"$tmp/sim-drive-remote.log" 2>&1 &
sim_pid=$!
pids+=("$sim_pid")
wait_tcp "$sim_pid" 127.0.0.1 "$can_port" 20 || fail_with_log "$tmp/sim-drive-remote.log"
http_port=$(free_port)
mav_port=$(free_udp_port)
serve_log="$tmp/remote-serve.log"
"$HEXD" serve --config config/xrhex.toml --can-interface "socketcand://127.0.0.1:$can_port/can0" \
  --http-listen "127.0.0.1:$http_port" --mavlink-listen "127.0.0.1:$mav_port" >"$serve_log" 2>&1 &
serve_pid=$!
pids+=("$serve_pid")
wait_tcp "$serve_pid" 127.0.0.1 "$http_port" 30 || fail_with_log "$serve_log"
timeout 90 "$PY" tests/interop/remote_bus.py --can-port "$can_port" --http-port "$http_port" \
  --dbc tests/data/odrive-cansimple-0.6.10.dbc || fail_with_log "$serve_log"
serve_done
kill -0 "$sim_pid" 2>/dev/null || fail_with_log "$tmp/sim-drive-remote.log"
stop_pid "$sim_pid"
check_log "$tmp/sim-drive-remote.log"
step_done "Remote bus"
fi

# ---- 2b. Remote bus on two buses: the legs split by side, 400 Hz, python-can on both channels ----
if wanted 2b; then
step "Remote bus, two buses: remote_bus.py --channels can0,can1 (config/xrhex-two-buses.toml, 400 Hz)"
can_port=$(free_port)
"$HEXD" sim-drive --config config/xrhex-two-buses.toml --listen "127.0.0.1:$can_port" --terrain slope:19:0 \
  >"$tmp/sim-drive-two.log" 2>&1 &
sim_pid=$!
pids+=("$sim_pid")
wait_tcp "$sim_pid" 127.0.0.1 "$can_port" 20 || fail_with_log "$tmp/sim-drive-two.log"
http_port=$(free_port)
mav_port=$(free_udp_port)
serve_log="$tmp/remote-two-serve.log"
"$HEXD" serve --config config/xrhex-two-buses.toml --can-interface "socketcand://127.0.0.1:$can_port/can0" \
  --http-listen "127.0.0.1:$http_port" --mavlink-listen "127.0.0.1:$mav_port" >"$serve_log" 2>&1 &
serve_pid=$!
pids+=("$serve_pid")
wait_tcp "$serve_pid" 127.0.0.1 "$http_port" 30 || fail_with_log "$serve_log"
timeout 90 "$PY" tests/interop/remote_bus.py --can-port "$can_port" --http-port "$http_port" \
  --rate-hz 400 --channels can0,can1 --dbc tests/data/odrive-cansimple-0.6.10.dbc || fail_with_log "$serve_log"
serve_done
kill -0 "$sim_pid" 2>/dev/null || fail_with_log "$tmp/sim-drive-two.log"
stop_pid "$sim_pid"
check_log "$tmp/sim-drive-two.log"
step_done "Remote bus, two buses"
fi

# ---- 3. MAVLink: pymavlink ground station against hexd serve --sim ----
if wanted 3; then
step "MAVLink: mavlink_interop.py (pymavlink ground station) against hexd serve --sim"
cp config/xrhex.toml "$tmp/serve.toml"
serve "$tmp/serve.toml" mavlink
timeout 120 "$PY" tests/interop/mavlink_interop.py --mavlink-port "$mav_port" --http-port "$http_port" || fail_with_log "$serve_log"
serve_done
step_done MAVLink
fi

# ---- 3b. MAVProxy: a stock ground station with api/mavproxy/hexdmodes.py ----
if wanted 3b; then
step "MAVProxy: mavproxy_interop.py (MAVProxy + hexdmodes module) against hexd serve --sim"
cp config/xrhex.toml "$tmp/serve.toml"
serve "$tmp/serve.toml" mavproxy
mkdir -p "$tmp/mavproxy"
timeout 120 "$PY" tests/interop/mavproxy_interop.py --mavlink-port "$mav_port" --http-port "$http_port" \
  --workdir "$tmp/mavproxy" || fail_with_log "$serve_log"
serve_done
step_done MAVProxy
fi

# ---- 3c. MAVSDK: the native binding's stock actions and telemetry ----
if wanted 3c; then
step "MAVSDK: mavsdk_interop.py (MAVSDK ground station, every stock action) against hexd serve --sim"
# MAVSDK's ground station is system 245: a second ground station, allowed the documented way
# (docs/mavlink-operators.md), so its heartbeats count and its telemetry is not credit-limited.
sed 's/^extra_gcs_system_ids = \[\]/extra_gcs_system_ids = [245]/' config/xrhex.toml > "$tmp/serve.toml"
grep -q '^extra_gcs_system_ids = \[245\]' "$tmp/serve.toml"
serve "$tmp/serve.toml" mavsdk
timeout 300 "$PY" tests/interop/mavsdk_interop.py --mavlink-port "$mav_port" --http-port "$http_port" \
  || fail_with_log "$serve_log"
serve_done
step_done MAVSDK
fi

# ---- 3d. IMU: the simulator's IMU stream into imu.source = "mavlink:udp:…" ----
if wanted 3d; then
step "IMU: imu_interop.py (serve --sim --imu-stream into imu.source = mavlink:udp, pymavlink GCS)"
sed 's/^terrain = "flat"/terrain = "slope:10:0"/' config/xrhex.toml >"$tmp/imu.toml"
grep -q '^terrain = "slope:10:0"' "$tmp/imu.toml" || { echo "no sim.terrain line in config/xrhex.toml" >&2; exit 1; }
http_port=$(free_port)
mav_port=$(free_udp_port)
relay_port=$(free_udp_port)
imu_port=$(free_udp_port)
serve_log="$tmp/imu.log"
"$HEXD" serve --sim --config "$tmp/imu.toml" \
  --http-listen "127.0.0.1:$http_port" --mavlink-listen "127.0.0.1:$mav_port" \
  --imu-source "mavlink:udp:127.0.0.1:$imu_port" --imu-stream "udp:127.0.0.1:$relay_port" >"$serve_log" 2>&1 &
serve_pid=$!
pids+=("$serve_pid")
wait_tcp "$serve_pid" 127.0.0.1 "$http_port" 30 || fail_with_log "$serve_log"
timeout 60 "$PY" tests/interop/imu_interop.py --mavlink-port "$mav_port" --http-port "$http_port" \
  --relay-port "$relay_port" --imu-port "$imu_port" || fail_with_log "$serve_log"
serve_done
step_done IMU
fi

# ---- 4. MAVLink signing: a serve with mavlink.signing_key ----
if wanted 4; then
step "MAVLink signing: mavlink_interop.py --signing-key against a serve with mavlink.signing_key"
key=$("$PY" -c 'import secrets; print(secrets.token_hex(32))')
config_with "$tmp/signing.toml" mavlink signing_key "\"$key\""
serve "$tmp/signing.toml" signing
timeout 60 "$PY" tests/interop/mavlink_interop.py --mavlink-port "$mav_port" --signing-key "$key" \
  || fail_with_log "$serve_log"
serve_done
step_done "MAVLink signing"
fi

# ---- 5. HTTP: schemathesis against api/openapi.yaml, bearer token set ----
if wanted 5; then
step "HTTP: schemathesis against api/openapi.yaml (serve with http.token)"
token=$("$PY" -c 'import secrets; print(secrets.token_hex(16))')
config_with "$tmp/token.toml" http token "\"$token\""
serve "$tmp/token.toml" http
code=$("$PY" - "http://127.0.0.1:$http_port/api/v1/status" <<'PYEOF'
import sys, urllib.error, urllib.request
try:
    print(urllib.request.urlopen(sys.argv[1], timeout=5).status)
except urllib.error.HTTPError as e:
    print(e.code)
PYEOF
)
[ "$code" = 401 ] || { echo "GET /api/v1/status without the token answered $code, expected 401" >&2; fail_with_log "$serve_log"; }
HEXD_TOKEN=$token ST_MAX_EXAMPLES=${ST_MAX_EXAMPLES:-200} \
  timeout 300 tests/interop/schemathesis.sh "http://127.0.0.1:$http_port" || fail_with_log "$serve_log"
serve_done
step_done schemathesis
fi

# ---- 6. Dashboard: headless Chromium against GET / of a serve with http.token ----
if wanted 6; then
step "Dashboard: dashboard.py (headless Chromium over CDP) against hexd serve --sim with http.token"
chromium=${CHROMIUM:-$(command -v chromium || true)}
[ -n "$chromium" ] || { echo "no chromium: apt-get install -y chromium (or set CHROMIUM)" >&2; exit 1; }
if [ ! -f "$tmp/token.toml" ]; then  # step 5 did not run
  token=$("$PY" -c 'import secrets; print(secrets.token_hex(16))')
  config_with "$tmp/token.toml" http token "\"$token\""
fi
serve "$tmp/token.toml" dashboard
mkdir -p target/ci-artifacts
timeout 120 "$PY" tests/interop/dashboard.py --http-port "$http_port" --token "$token" \
  --chromium "$chromium" --screenshot target/ci-artifacts/dashboard.png || fail_with_log "$serve_log"
serve_done
step_done Dashboard
fi

# ---- 7. Recording: serve --sim --record, read back with the Python mcap reader ----
if wanted 7; then
step "Recording: recording_interop.py (Python mcap reader) on a hexd serve --sim --record"
http_port=$(free_port)
mav_port=$(free_udp_port)
serve_log="$tmp/record-serve.log"
"$HEXD" serve --sim --config config/xrhex.toml --record "$tmp/sim.mcap" \
  --http-listen "127.0.0.1:$http_port" --mavlink-listen "127.0.0.1:$mav_port" >"$serve_log" 2>&1 &
serve_pid=$!
pids+=("$serve_pid")
wait_tcp "$serve_pid" 127.0.0.1 "$http_port" 30 || fail_with_log "$serve_log"
timeout 90 "$PY" tests/interop/recording_interop.py --http-port "$http_port" --mavlink-port "$mav_port" \
  --file "$tmp/sim.mcap" || fail_with_log "$serve_log"
serve_done
# A recording cut short by SIGKILL, recovered and read back (the script runs its own serve).
timeout 120 "$PY" tests/interop/recording_crash_interop.py --hexd "$HEXD" --config config/xrhex.toml \
  --dir "$tmp" || { cat "$tmp/crash-serve.log" >&2; exit 1; }
step_done Recording
fi

# ---- 8. Load target: 1,000 idle sockets + 20 k-datagram MAVLink flood at once ----
if wanted 8; then
step "Load target: load_target.py (1,000 idle HTTP sockets + 20 k MAVLink datagrams) against hexd serve --sim"
# The server needs a descriptor per socket: raise this shell's soft limit (inherited by the
# server) to the hard limit; load_target.py checks its own.
ulimit -Sn "$(ulimit -Hn)" 2>/dev/null || true
[ "$(ulimit -Sn)" = unlimited ] || [ "$(ulimit -Sn)" -ge 1200 ] \
  || { echo "ulimit -n $(ulimit -Sn): the load target needs about 1,100 descriptors" >&2; exit 1; }
sed -e 's/^max_connections = 64 /max_connections = 2048 /' -e 's/^max_connections_per_client = 32 /max_connections_per_client = 2048 /' config/xrhex.toml >"$tmp/load.toml"
grep -q '^max_connections = 2048 ' "$tmp/load.toml" || { echo "no max_connections line to raise" >&2; exit 1; }
serve "$tmp/load.toml" load
mkdir -p target/ci-artifacts
timeout 120 "$PY" tests/interop/load_target.py --http-port "$http_port" --mavlink-port "$mav_port" \
  --json target/ci-artifacts/load_target.json || fail_with_log "$serve_log"
serve_done
step_done "Load target"
fi

echo
echo "interop: all passed in $((SECONDS - t_all)) s"
