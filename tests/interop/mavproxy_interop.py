#!/usr/bin/env python3
"""A stock MAVProxy (from requirements.txt) as the ground station of a real `hexd serve --sim`.

MAVProxy runs as a subprocess with `--load-module hexdmodes` (api/mavproxy/hexdmodes.py on
PYTHONPATH); this script types its commands on stdin, reads its console on stdout, and checks
what hexd did over HTTP (`/api/v1/status`). A second station (pymavlink, dialect `all`) decodes
the telemetry and checks its flags. Every wait is bounded; MAVProxy is stopped on exit.

Checks:
  * the mode names come from AVAILABLE_MODES: "hexdmodes: vehicle 1 modes: SIT (0), ...",
    MAVProxy announces "Mode SIT", `mode GUIDED` is refused as unknown;
  * every mode switched by name (`mode STAND` ...), each reported by hexd and announced by
    MAVProxy; arm / disarm by MAVProxy's `arm throttle` / `disarm`;
  * speed from the GCS in WALK: `setspeed` (DO_CHANGE_SPEED, m/s) and `rc 3 PWM`
    (RC_CHANNELS_OVERRIDE, Rover's throttle channel);
  * the parameters arrive within 3 s of start (hexd answers MAVFTP at once, MAVProxy falls
    back to PARAM_REQUEST_LIST), printed as a measured number;
  * no "fence breach" and no battery fault on connect; pymavlink decodes SYS_STATUS,
    BATTERY_STATUS, HEARTBEAT, ESC_INFO and CURRENT_MODE and finds no flag hexd does not mean;
  * a drive dropping off the bus (simulator fault) reaches MAVProxy as STATUSTEXT
    "motor 3 (left_rear) offline" and "... online"; one `disarm` then clears the fault once the
    drive is back, and `arm throttle` works again;
  * a second, stock MAVProxy (no hexdmodes: ArduPilot Rover's names) shows sit as MANUAL and
    stand as ACRO; while walking its `mode RTL` and `mode MANUAL` are refused with the reason
    and change nothing, and `mode HOLD` stops the walk (reactive stand);
  * pause-and-stand: the module's `pause` / `resume`, a repeated `mode REACTIVE_STAND` while
    paused keeps the pause, and stock `long DO_PAUSE_CONTINUE 0` / `1`.
"""

import argparse
import json
import os
import queue
import struct
import subprocess
import sys
import threading
import time
import urllib.request

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def fail(msg):
    sys.exit("FAIL: " + msg)


class Api:
    def __init__(self, port):
        self.base = "http://127.0.0.1:%d/api/v1" % port

    def call(self, method, path, body=None):
        req = urllib.request.Request(self.base + path, method=method,
                                     data=None if body is None else json.dumps(body).encode(),
                                     headers={"content-type": "application/json"})
        with urllib.request.urlopen(req, timeout=5) as r:
            return json.load(r)

    def status(self):
        return self.call("GET", "/status")

    def wait(self, what, pred, limit):
        deadline = time.monotonic() + limit
        s = None
        while time.monotonic() < deadline:
            s = self.status()
            if pred(s):
                return s
            time.sleep(0.05)
        fail("%s: not within %.0f s (state %s, behavior %s, armed %s, walk_speed %s)" % (
            what, limit, s and s["state"], s and s["behavior"], s and s["armed"],
            s and s.get("walk_speed")))


class MavProxy:
    """MAVProxy with a piped console."""

    def __init__(self, mav_port, workdir, hexdmodes=True):
        env = dict(os.environ)
        env["PYTHONPATH"] = os.path.join(ROOT, "api", "mavproxy") + os.pathsep + env.get("PYTHONPATH", "")
        env["HOME"] = workdir  # no ~/.mavproxy startup scripts of the machine
        env.pop("MAVLINK20", None)  # MAVProxy chooses its protocol itself
        exe = os.path.join(os.path.dirname(sys.executable), "mavproxy.py")
        self.t0 = time.monotonic()
        self.p = subprocess.Popen(
            [sys.executable, exe, "--master=udpout:127.0.0.1:%d" % mav_port, "--no-state",
             "--source-system=255"] + (["--load-module=hexdmodes"] if hexdmodes else []),
            cwd=workdir, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True, bufsize=1)
        self.lines = []
        self.q = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.p.stdout:
            line = line.rstrip("\n")
            self.lines.append(line)
            self.q.put((time.monotonic(), line))

    def send(self, cmd):
        print(">>> " + cmd, flush=True)
        self.p.stdin.write(cmd + "\n")
        self.p.stdin.flush()

    def drain(self):
        """Forget the console lines not yet read, so the next expect sees only newer ones."""
        while True:
            try:
                self.q.get_nowait()
            except queue.Empty:
                return

    def expect(self, text, limit):
        """Wait for a console line containing `text`; return the time it arrived."""
        deadline = time.monotonic() + limit
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                fail("MAVProxy did not print %r within %.0f s; last lines:\n  %s" % (
                    text, limit, "\n  ".join(self.lines[-25:])))
            try:
                t, line = self.q.get(timeout=left)
            except queue.Empty:
                continue
            if text in line:
                return t

    def stop(self):
        """End of input (MAVProxy's console then shuts down cleanly), SIGTERM, SIGKILL, each
        after a bounded wait."""
        for step in (self.p.stdin.close, self.p.terminate, self.p.kill):
            if self.p.poll() is not None:
                return
            try:
                step()
            except OSError:
                pass
            try:
                self.p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                pass


# ESC_FAILURE_FLAGS and ESC_CONNECTION_TYPE values (common.xml), unknown to pymavlink 2.4.50.
ESC_FAILURE_OVER_TEMPERATURE = 4
ESC_FAILURE_GENERIC = 64
ESC_CONNECTION_TYPE_CAN = 4


class EscInfo:
    """ESC_INFO (290), which pymavlink 2.4.50 does not know (UNKNOWN_290): decoded from the
    frame by its wire order (time_usec u64, error_count u32[4], counter u16, failure_flags
    u16[4], temperature i16[4], index, count, connection_type, info u8), MAVLink 2 trailing
    zeros restored."""

    def __init__(self, frame):
        frame = bytes(frame)
        n = frame[1]
        payload = frame[10:10 + n] + bytes(46 - n)
        v = struct.unpack("<Q4IH4H4h4B", payload)
        self.error_count = v[1:5]
        self.failure_flags = v[6:10]
        self.temperature = v[10:14]
        self.index, self.count, self.connection_type, self.info = v[14:18]

    def get_type(self):
        return "ESC_INFO"


def check_flags(mav_port, seconds=3.0):
    """A second station decodes the telemetry; only the flags hexd means may be set."""
    m = mavutil.mavlink_connection("udpout:127.0.0.1:%d" % mav_port, source_system=254,
                                   dialect="all")
    ml = mavutil.mavlink
    try:
        seen = {}
        deadline = time.monotonic() + seconds
        last_hb = 0.0
        while time.monotonic() < deadline:
            if time.monotonic() - last_hb > 0.5:
                m.mav.heartbeat_send(ml.MAV_TYPE_GCS, ml.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                m.mav.command_long_send(1, 1, ml.MAV_CMD_REQUEST_MESSAGE, 0, 436, 0, 0, 0, 0, 0, 0)
                last_hb = time.monotonic()
            msg = m.recv_match(blocking=True, timeout=0.2)
            if msg is None:
                continue
            if msg.get_type() == "UNKNOWN_290":
                msg = EscInfo(msg.get_msgbuf())
            seen.setdefault(msg.get_type(), []).append(msg)
        need = ["HEARTBEAT", "SYS_STATUS", "BATTERY_STATUS", "ESC_INFO", "CURRENT_MODE"]
        missing = [t for t in need if t not in seen]
        if missing:
            fail("flags station did not receive %s (got %s)" % (missing, sorted(seen)))
        prearm = ml.MAV_SYS_STATUS_PREARM_CHECK  # health: an arm would be accepted now
        ours = ml.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | ml.MAV_SYS_STATUS_SENSOR_BATTERY | prearm
        fence = ml.MAV_SYS_STATUS_GEOFENCE  # health "no breach": there is no fence
        for s in seen["SYS_STATUS"]:
            for f, meant in (("onboard_control_sensors_present", ours),
                             ("onboard_control_sensors_enabled", ours),
                             ("onboard_control_sensors_health", ours | fence)):
                if getattr(s, f) & ~meant:
                    fail("SYS_STATUS.%s = %#x has bits hexd does not mean" % (f, getattr(s, f)))
            if not s.onboard_control_sensors_health & fence:
                fail("SYS_STATUS health without GEOFENCE: a GCS shows a fence breach")
            if not s.onboard_control_sensors_health & prearm:
                fail("SYS_STATUS PREARM_CHECK unhealthy in standby with every drive online")
            for f in ("onboard_control_sensors_present_extended",
                      "onboard_control_sensors_enabled_extended",
                      "onboard_control_sensors_health_extended",
                      "drop_rate_comm", "errors_count2", "errors_count3", "errors_count4"):
                if getattr(s, f) != 0:
                    fail("SYS_STATUS.%s = %r, expected 0" % (f, getattr(s, f)))
        for b in seen["BATTERY_STATUS"]:
            if b.fault_bitmask != 0:
                fail("BATTERY_STATUS.fault_bitmask = %#x (no battery fault is known)" % b.fault_bitmask)
            if b.mode != ml.MAV_BATTERY_MODE_UNKNOWN or \
                    b.charge_state != ml.MAV_BATTERY_CHARGE_STATE_UNDEFINED:
                fail("BATTERY_STATUS mode %r / charge_state %r claim a state" % (b.mode, b.charge_state))
        for h in seen["HEARTBEAT"]:
            meant = ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | ml.MAV_MODE_FLAG_SAFETY_ARMED
            if h.base_mode & ~meant:
                fail("HEARTBEAT.base_mode = %#x" % h.base_mode)
        known = ESC_FAILURE_OVER_TEMPERATURE | ESC_FAILURE_GENERIC
        for e in seen["ESC_INFO"]:
            if any(f & ~known for f in e.failure_flags) or any(e.failure_flags):
                fail("ESC_INFO.failure_flags = %r on a cool, error-free simulator" % (e.failure_flags,))
            motors = e.count - e.index
            if e.info != (1 << min(motors, 4)) - 1:
                fail("ESC_INFO index %d info = %#x: every simulated motor is online" % (e.index, e.info))
            if e.connection_type != ESC_CONNECTION_TYPE_CAN:
                fail("ESC_INFO.connection_type = %r" % e.connection_type)
        for c in seen["CURRENT_MODE"]:
            if c.standard_mode != ml.MAV_STANDARD_MODE_NON_STANDARD:
                fail("CURRENT_MODE.standard_mode = %r" % c.standard_mode)
        print("flags: %s decoded, no flag hexd does not mean" % ", ".join(
            "%d %s" % (len(seen[t]), t) for t in need))
    finally:
        m.close()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--mavlink-port", type=int, required=True)
    ap.add_argument("--http-port", type=int, required=True)
    ap.add_argument("--workdir", required=True, help="scratch folder for MAVProxy")
    a = ap.parse_args()
    api = Api(a.http_port)
    api.wait("drives online", lambda s: s["state"] == "standby", 20)

    mp = MavProxy(a.mavlink_port, a.workdir)
    try:
        # Timed from MAVProxy's first sight of the vehicle, not from its start: a loaded machine
        # takes seconds just to start Python. A MAVFTP timeout would cost ~10 s more.
        t_vehicle = mp.expect("Detected vehicle 1:1", 15)
        print("vehicle detected %.2f s after MAVProxy started" % (t_vehicle - mp.t0))
        t_modes = mp.expect("hexdmodes: vehicle 1 modes: SIT (0), STAND (1), REACTIVE_STAND (4), "
                            "WALK (100), REACTIVE_WALK (101)", 15)
        print("modes learned %.2f s after the vehicle was detected" % (t_modes - t_vehicle))
        n_params = len(api.call("GET", "/params")["params"])
        t_params = mp.expect("Received %d parameters" % n_params, 15)
        print("all parameters %.2f s after the vehicle was detected" % (t_params - t_vehicle))
        if t_params - t_vehicle > 3.0:
            fail("parameters took %.2f s after the vehicle was detected (MAVFTP must be answered "
                 "at once)" % (t_params - t_vehicle))
        mp.expect("Mode SIT", 10)

        mp.send("mode GUIDED")
        mp.expect("Unknown mode GUIDED", 5)

        check_flags(a.mavlink_port)

        mp.send("arm throttle")
        api.wait("armed by MAVProxy", lambda s: s["armed"], 5)

        # Every mode by name, in an order the transition table allows.
        for name in ["STAND", "REACTIVE_STAND", "WALK", "REACTIVE_WALK", "STAND", "SIT"]:
            mp.send("mode " + name)
            api.wait("hexd in %s" % name, lambda s, n=name.lower(): s["behavior"] == n, 5)
            mp.expect("Mode " + name, 5)
            if name == "STAND":
                time.sleep(1.0)  # the open-loop stand-up lifts the body first

        # Speed from the GCS in WALK.
        mp.send("mode STAND")
        api.wait("stand", lambda s: s["behavior"] == "stand", 5)
        time.sleep(1.0)
        mp.send("mode WALK")
        api.wait("walk", lambda s: s["behavior"] == "walk", 5)
        s = api.status()
        if s["walk_speed"] != 0:
            fail("walk moved before any speed was given: %r" % s["walk_speed"])
        mp.send("setspeed 0.231")  # m/s: half the default walk's nominal 0.461 m/s
        # /status reports the ramped speed command (0.5 here; lower while heat slows the walk).
        api.wait("setspeed walks", lambda s: 0.2 < s["walk_speed"] <= 0.5 + 1e-6, 15)
        mp.send("rc 3 1300")  # Rover's throttle channel below 1500: backward at 40 %
        api.wait("rc 3 walks backward", lambda s: -0.4 - 1e-6 <= s["walk_speed"] < -0.15, 15)
        # Pause-and-stand with the module's commands; a repeated HOLD keeps the pause.
        mp.send("pause")
        api.wait("pause", lambda s: s["paused"] and s["behavior"] == "reactive_stand", 5)
        mp.drain()
        mp.send("mode REACTIVE_STAND")
        mp.expect("Got COMMAND_ACK: DO_SET_MODE: ACCEPTED", 5)
        time.sleep(0.5)
        if not api.status()["paused"]:
            fail("a repeated REACTIVE_STAND (HOLD) un-paused the robot")
        mp.send("resume")
        api.wait("resume", lambda s: not s["paused"] and s["behavior"] == "walk", 5)
        mp.send("rc 3 0")  # released: MAVProxy stops sending, hexd stops after 1 s
        api.wait("rc released stops", lambda s: s["walk_speed"] == 0, 15)
        mp.send("mode STAND")
        api.wait("stand", lambda s: s["behavior"] == "stand", 5)

        # A drive off the bus: per-motor facts as STATUSTEXT; one disarm clears the fault.
        api.call("POST", "/sim/fault", {"fault": "offline", "leg": 2, "offline": True})
        mp.expect("motor 3 (left_rear) offline", 5)
        api.wait("fault", lambda s: s["state"] == "fault", 5)
        mp.send("disarm")
        mp.expect("the fault remains", 5)
        api.call("POST", "/sim/fault", {"fault": "clear"})
        mp.expect("motor 3 (left_rear) online", 5)
        api.wait("fault cleared by itself", lambda s: s["state"] == "standby", 5)
        mp.send("arm throttle")
        api.wait("armed again after one disarm", lambda s: s["armed"], 5)
        mp.send("disarm")
        api.wait("disarmed", lambda s: not s["armed"], 5)

        for bad in ("fence breach", "Unknown custom mode", "DEEP_DISCHARGE"):
            hits = [ln for ln in mp.lines if bad.lower() in ln.lower()]
            if hits:
                fail("MAVProxy printed %r: %s" % (bad, hits[:3]))
    except SystemExit:
        print("---- MAVProxy console, last lines:\n  " + "\n  ".join(mp.lines[-30:]))
        raise
    finally:
        mp.stop()
    stock_mode_hold(a, api)
    print("mavproxy_interop: all passed")


def stock_mode_hold(a, api):
    """A stock MAVProxy, without hexdmodes, names hexd's modes with ArduPilot Rover's table
    (hexd says it is an ArduPilot rover): its `mode HOLD` must stop a walk, and Rover modes
    hexd does not have (RTL) must be refused without a change."""
    mp = MavProxy(a.mavlink_port, a.workdir, hexdmodes=False)
    try:
        mp.expect("Detected vehicle 1:1", 15)
        mp.expect("Mode MANUAL", 10)  # sit is Rover's MANUAL (0)
        mp.send("arm throttle")
        api.wait("armed by a stock MAVProxy", lambda s: s["armed"], 5)
        api.call("PUT", "/behavior", {"behavior": "stand"})
        mp.expect("Mode ACRO", 5)  # stand is Rover's ACRO (1)
        time.sleep(1.0)
        api.call("PUT", "/behavior", {"behavior": "walk"})
        api.wait("walk", lambda s: s["behavior"] == "walk", 5)
        mp.send("mode RTL")
        mp.expect("(ArduPilot Rover RTL) is not a hexd mode", 5)
        mp.send("mode MANUAL")  # sit: refused from a walk (stop first)
        mp.expect("stop walking first", 5)
        time.sleep(0.5)
        if api.status()["behavior"] != "walk":
            fail("a refused stock mode changed the walk: %s" % api.status()["behavior"])
        # Pause-and-stand as the README gives it for a stock MAVProxy.
        mp.send("long DO_PAUSE_CONTINUE 0")
        api.wait("stock pause", lambda s: s["paused"] and s["behavior"] == "reactive_stand", 5)
        mp.send("long DO_PAUSE_CONTINUE 1")
        api.wait("stock resume", lambda s: not s["paused"] and s["behavior"] == "walk", 5)
        mp.send("mode HOLD")
        api.wait("stock `mode HOLD` stops the walk", lambda s: s["behavior"] == "reactive_stand", 5)
        mp.expect("Mode HOLD", 5)
        mp.send("disarm")
        api.wait("disarmed", lambda s: not s["armed"], 5)
        print("stock MAVProxy: mode HOLD stops the walk (reactive stand), mode RTL and MANUAL "
              "refused while walking")
    except SystemExit:
        print("---- stock MAVProxy console, last lines:\n  " + "\n  ".join(mp.lines[-30:]))
        raise
    finally:
        mp.stop()


if __name__ == "__main__":
    main()
