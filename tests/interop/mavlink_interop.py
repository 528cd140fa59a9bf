#!/usr/bin/env python3
"""pymavlink as a ground station against a running `hexd serve --sim`.

Usage:
    mavlink_interop.py --mavlink-port PORT [--host 127.0.0.1] [--http-port P]  # the interop test
    mavlink_interop.py --mavlink-port PORT --bench 500              # command -> ACK latency
    mavlink_interop.py --mavlink-port PORT --signing-key HEX        # server has that signing_key

The test: wait for the heartbeat (autopilot ARDUPILOTMEGA); (with --http-port) every ArduPilot
Rover mode by pymavlink's stock name (what a stock MAVProxy's `mode HOLD` sends), from a stand
and from a walk: accepted ones never walk, refused ones change nothing; then with hexd's names
(api/custom_mode_map.json): arm; stand -> reactive stand via DO_SET_MODE (ACK ACCEPTED,
heartbeat custom_mode following); ESC_TELEMETRY_1_TO_4/5_TO_8 carry six motor temperatures and
SYS_STATUS a voltage (with --http-port: equal to HTTP /status); walk, DO_PAUSE_CONTINUE(0) ->
reactive stand, (1) -> walking again; (with --http-port) MANUAL_CONTROL steers the walk and its
silence stops it; refused commands get DENIED; an unknown command id gets UNSUPPORTED; parameter
list, set and a refused set (unchanged value + STATUSTEXT); heartbeats stop while walking (other
messages keep coming) -> pause-and-stand within FS_GCS_TIMEOUT + 1 s, and DO_PAUSE_CONTINUE(1)
resumes the walk; random garbage datagrams -> the server keeps answering and counts them in
SYS_STATUS errors_comm; mavutil set_mode() and the SET_MODE message bring it back to sit.

--signing-key: MAVLink 1, unsigned, wrongly signed and replayed frames get no answer at all (and
count in SYS_STATUS errors_count1); signed frames are answered, and everything hexd sends is
signed with the key.

Every wait is bounded; any failure exits 1 with a message saying what was expected.
"""

import argparse
import json
import os
import random
import statistics
import sys
import time
import urllib.request

# MAVLink 2 parsing (hexd sends MAVLink 2 only; ESC_TELEMETRY ids are > 255).
os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

mavlink = mavutil.mavlink
HERE = os.path.dirname(os.path.abspath(__file__))
MODE_MAP_FILE = os.path.join(HERE, "..", "..", "api", "custom_mode_map.json")

SIT, STAND, REACTIVE_STAND, WALK, REACTIVE_WALK = 0, 1, 4, 100, 101
RESULT_NAMES = {
    v: k
    for k, v in vars(mavlink).items()
    if k.startswith("MAV_RESULT_") and isinstance(v, int)
}


class Failure(Exception):
    pass


def result_name(r):
    return RESULT_NAMES.get(r, str(r))


class Gcs:
    def __init__(self, host, port):
        self.m = mavutil.mavlink_connection(
            f"udpout:{host}:{port}",
            source_system=255,
            source_component=190,
            dialect="ardupilotmega",
        )
        self.host, self.port = host, port
        self.target_system = 1
        self.target_component = 1
        # Another node (a rover's system id and type) heartbeating at 5 Hz from pump() while
        # set: it must never hold the ground-station failsafe off.
        self.masker = None
        self.last_mask_sent = 0.0
        self.heartbeats_on = True
        self.last_hb_sent = 0.0
        self.last_heartbeat = None  # the robot's last HEARTBEAT
        self.manual = None  # (x, r): MANUAL_CONTROL sent at 10 Hz by pump() while set
        self.last_manual_sent = 0.0
        self.texts = []

    # -- plumbing

    def send_heartbeat(self):
        self.m.mav.heartbeat_send(
            mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
        )
        self.last_hb_sent = time.monotonic()

    def pump(self, timeout=0.05):
        """Receive one message (or None), keeping our 1 Hz heartbeat going."""
        if self.heartbeats_on and time.monotonic() - self.last_hb_sent >= 1.0:
            self.send_heartbeat()
        if self.masker is not None and time.monotonic() - self.last_mask_sent >= 0.2:
            self.masker.mav.heartbeat_send(
                mavlink.MAV_TYPE_GROUND_ROVER, mavlink.MAV_AUTOPILOT_GENERIC, 0, 0,
                mavlink.MAV_STATE_ACTIVE,
            )
            self.last_mask_sent = time.monotonic()
        if self.manual is not None and time.monotonic() - self.last_manual_sent >= 0.1:
            x, r = self.manual
            self.m.mav.manual_control_send(self.target_system, x, 0, 500, r, 0)
            self.last_manual_sent = time.monotonic()
        msg = self.m.recv_match(blocking=True, timeout=timeout)
        if msg is None or msg.get_srcSystem() != self.target_system:
            return None
        t = msg.get_type()
        if t == "HEARTBEAT":
            self.last_heartbeat = msg
        elif t == "STATUSTEXT":
            self.texts.append(msg.text)
            print(f"   statustext: {msg.text}")
        return msg

    def saw_text(self, needle, within, since=0):
        """A STATUSTEXT containing `needle` among those received from index `since` on, or
        arriving within `within`."""
        if any(needle in t for t in self.texts[since:]):
            return True
        return self.poll(lambda m: m.get_type() == "STATUSTEXT" and needle in m.text, within) is not None

    def poll(self, pred, within):
        """The first message for which pred is truthy (or pred's value), None after `within`."""
        deadline = time.monotonic() + within
        while time.monotonic() < deadline:
            msg = self.pump()
            if msg is not None:
                r = pred(msg)
                if r is not None and r is not False:
                    return msg if r is True else r
        return None

    def wait(self, pred, within, what):
        r = self.poll(pred, within)
        if r is None:
            raise Failure(f"timed out after {within:.1f} s waiting for {what}")
        return r

    def command(self, cmd, p1=0, p2=0, p3=0, p4=0, p5=0, p6=0, p7=0, within=3.0):
        """COMMAND_LONG; returns the COMMAND_ACK result for this command id."""
        self.m.mav.command_long_send(
            self.target_system, self.target_component, cmd, 0, p1, p2, p3, p4, p5, p6, p7
        )
        ack = self.wait(
            lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd,
            within,
            f"COMMAND_ACK for command {cmd}",
        )
        return ack.result

    def command_until(self, cmd, *params, within=20.0, what=""):
        """Retry while TEMPORARILY_REJECTED (drives starting, a stand still rising)."""
        deadline = time.monotonic() + within
        while True:
            r = self.command(cmd, *params)
            if r != mavlink.MAV_RESULT_TEMPORARILY_REJECTED or time.monotonic() > deadline:
                return r
            time.sleep(0.3)

    def send_until(self, send, cmd, within=20.0):
        """send() something answered by a COMMAND_ACK for `cmd`; retry while
        TEMPORARILY_REJECTED. Returns the result."""
        deadline = time.monotonic() + within
        while True:
            send()
            ack = self.wait(
                lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd,
                3.0,
                f"COMMAND_ACK for command {cmd}",
            )
            if ack.result != mavlink.MAV_RESULT_TEMPORARILY_REJECTED or time.monotonic() > deadline:
                return ack.result
            time.sleep(0.3)

    def expect(self, result, wanted, what):
        if result != wanted:
            recent = "; ".join(self.texts[-3:])
            raise Failure(
                f"{what}: expected {result_name(wanted)}, got {result_name(result)}"
                + (f" (statustext: {recent})" if recent else "")
            )
        print(f"ok {what}: {result_name(result)}")

    def arm(self, what):
        """Arm (retrying while the drives start) and wait for the armed HEARTBEAT."""
        r = self.command_until(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        self.expect(r, mavlink.MAV_RESULT_ACCEPTED, what)
        self.wait(
            lambda m: m.get_type() == "HEARTBEAT" and m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
            3.0,
            "HEARTBEAT with SAFETY_ARMED",
        )

    def set_mode(self, mode, what):
        r = self.command_until(
            mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode
        )
        self.expect(r, mavlink.MAV_RESULT_ACCEPTED, what)
        self.wait_mode(mode, 3.0)

    def wait_mode(self, mode, within):
        self.wait(
            lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == mode,
            within,
            f"HEARTBEAT with custom_mode {mode}",
        )
        print(f"ok heartbeat custom_mode {mode} ({self.m.flightmode})")

    # -- parameters

    def param_set(self, name, value, within=3.0):
        self.m.mav.param_set_send(
            self.target_system,
            self.target_component,
            name.encode(),
            value,
            mavlink.MAV_PARAM_TYPE_REAL32,
        )
        msg = self.wait(
            lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name,
            within,
            f"PARAM_VALUE {name}",
        )
        return msg.param_value

    def param_list(self, within=5.0):
        self.m.mav.param_request_list_send(self.target_system, self.target_component)
        params, count = {}, None
        deadline = time.monotonic() + within
        while time.monotonic() < deadline and (count is None or len(params) < count):
            msg = self.pump()
            if msg is not None and msg.get_type() == "PARAM_VALUE":
                if msg.param_type != mavlink.MAV_PARAM_TYPE_REAL32:
                    raise Failure(f"{msg.param_id} is not REAL32")
                count = msg.param_count
                params[msg.param_index] = (msg.param_id, msg.param_value)
        if count is None or len(params) != count:
            raise Failure(f"param list incomplete: {len(params)} of {count}")
        return {name: value for name, value in params.values()}


def http_status(base):
    with urllib.request.urlopen(f"{base}/api/v1/status", timeout=5) as r:
        return json.load(r)


def install_mode_map(gcs_type):
    """What api/mavlink.md tells pymavlink users to do: custom_mode numbers -> names."""
    with open(MODE_MAP_FILE) as f:
        mode_map = {int(k): v for k, v in json.load(f).items()}
    mavutil.AP_MAV_TYPE_MODE_MAP[gcs_type] = mode_map
    return mode_map


def garbage(gcs, n=60):
    rng = random.Random(6)
    for _ in range(n):
        gcs.m.write(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 280))))
    # A real frame with a broken CRC, a truncated one and frame starts with nothing after.
    frame = bytearray(
        gcs.m.mav.param_request_list_encode(gcs.target_system, gcs.target_component).pack(gcs.m.mav)
    )
    bad = bytearray(frame)
    bad[-1] ^= 0xFF
    gcs.m.write(bytes(bad))
    gcs.m.write(bytes(frame[: len(frame) - 4]))
    gcs.m.write(b"\xfd")
    gcs.m.write(b"\xfe\x09")


def manual_control(gcs, http):
    """MANUAL_CONTROL x -> walk speed, r -> turn (r + = clockwise, turn + = left), seen in HTTP
    /status (the walk ramps, so wait for it); silence for 1 s -> speed and turn back to 0."""
    deadline = time.monotonic() + 10.0
    st = None
    while time.monotonic() < deadline:
        gcs.m.mav.manual_control_send(gcs.target_system, 600, 0, 500, -300, 0)
        gcs.poll(lambda m: False, 0.1)
        st = http_status(http)
        if st["walk_speed"] > 0.1 and st["walk_turn"] > 0.05:
            break
    else:
        raise Failure(
            "MANUAL_CONTROL x=600 r=-300 while walking: /status walk_speed/turn "
            f"{st['walk_speed']:.3f}/{st['walk_turn']:.3f}, expected > 0 (forward, left)"
        )
    if st["walk_speed"] > 0.6 + 1e-6 or st["walk_turn"] > 0.3 + 1e-6:
        raise Failure(f"walk command beyond x/1000, -r/1000: {st['walk_speed']}, {st['walk_turn']}")
    print(f"ok MANUAL_CONTROL steers the walk (speed {st['walk_speed']:.2f}, turn {st['walk_turn']:.2f})")
    deadline = time.monotonic() + 8.0
    while time.monotonic() < deadline:
        gcs.poll(lambda m: False, 0.2)
        st = http_status(http)
        if abs(st["walk_speed"]) < 0.02 and abs(st["walk_turn"]) < 0.02:
            break
    else:
        raise Failure(
            f"MANUAL_CONTROL stopped, but after 8 s walk_speed/turn are "
            f"{st['walk_speed']:.3f}/{st['walk_turn']:.3f}, expected back to 0"
        )
    if st["behavior"] != "walk":
        raise Failure(f"behavior {st['behavior']} after MANUAL_CONTROL, expected walk")
    print("ok MANUAL_CONTROL silence: speed and turn back to 0")


def stock_rover_modes(gcs):
    """A stock pymavlink names hexd's modes with ArduPilot Rover's table (hexd says it is an
    ArduPilot rover), and a stock MAVProxy's `mode NAME` is this set_mode. Every Rover mode by
    that name, from a stand and from a walk: an accepted one never lands on a walk, a refused
    one leaves the behavior as it was."""
    table = gcs.m.mode_mapping()
    if table is None or table.get("HOLD") != 4 or table.get("MANUAL") != 0:
        raise Failure(f"expected pymavlink's stock Rover table, got {table}")

    def current():
        return gcs.last_heartbeat.custom_mode

    def put(start):
        if current() == start:
            return
        if start == WALK and current() != STAND:
            put(STAND)
        gcs.set_mode(start, f"set up {start}")
        if start == STAND:
            time.sleep(1.0)  # the open-loop stand-up lifts the body first

    for start in (STAND, WALK):
        for name, number in sorted(table.items(), key=lambda kv: kv[1]):
            put(start)
            r = gcs.send_until(lambda: gcs.m.set_mode(name), mavlink.MAV_CMD_DO_SET_MODE)
            if r == mavlink.MAV_RESULT_ACCEPTED:
                gcs.wait_mode(number, 3.0)
                if number in (WALK, REACTIVE_WALK):
                    raise Failure(f"stock `mode {name}` ({number}) from {start} walks")
                print(f"ok stock mode {name} ({number}) from {start}: accepted, not a walk")
            elif r == mavlink.MAV_RESULT_DENIED:
                changed = gcs.poll(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode != start, 0.3)
                if changed is not None:
                    raise Failure(f"stock `mode {name}` refused but the mode became {changed.custom_mode}")
                print(f"ok stock mode {name} ({number}) from {start}: refused, still {start}")
            else:
                raise Failure(f"stock `mode {name}` from {start}: {result_name(r)}")
    put(STAND)
    gcs.set_mode(SIT, "sit after the stock modes")


def run_test(gcs, http=None):
    t_start = time.monotonic()
    gcs.send_heartbeat()
    hb = gcs.wait(lambda m: m.get_type() == "HEARTBEAT", 20.0, "the first HEARTBEAT")
    if hb.autopilot != mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
        raise Failure(f"autopilot {hb.autopilot}, expected ARDUPILOTMEGA")
    if not hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        raise Failure("base_mode lacks CUSTOM_MODE_ENABLED")
    if http is not None:
        # Before hexd's names are installed: what a stock pymavlink / MAVProxy sends.
        gcs.arm("arm")
        stock_rover_modes(gcs)
        r = gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        gcs.expect(r, mavlink.MAV_RESULT_ACCEPTED, "disarm after the stock modes")
    mode_map = install_mode_map(hb.type)
    name = mode_map.get(hb.custom_mode, "?")
    print(f"ok heartbeat: type {hb.type}, custom_mode {hb.custom_mode} ({name})")
    if gcs.m.mode_mapping() is None or gcs.m.mode_mapping().get("REACTIVE_STAND") != REACTIVE_STAND:
        raise Failure(f"custom mode map not usable by pymavlink: {gcs.m.mode_mapping()}")

    # Arm (retry while the drives are still starting).
    gcs.arm("arm")

    # A refused transition: sit -> walk is not in the supervisor's table.
    r = gcs.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, WALK)
    gcs.expect(r, mavlink.MAV_RESULT_DENIED, "walk while sitting (refused by the supervisor)")
    r = gcs.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 9)
    gcs.expect(r, mavlink.MAV_RESULT_DENIED, "unknown custom mode 9")

    gcs.set_mode(STAND, "DO_SET_MODE stand")
    gcs.set_mode(REACTIVE_STAND, "DO_SET_MODE reactive stand")
    if gcs.m.flightmode != mode_map[REACTIVE_STAND]:
        raise Failure(f"pymavlink shows mode {gcs.m.flightmode!r}, expected REACTIVE_STAND")

    # Telemetry: six motor temperatures and a battery voltage.
    seen = {}

    def telemetry(m):
        t = m.get_type()
        if t in ("ESC_TELEMETRY_1_TO_4", "ESC_TELEMETRY_5_TO_8"):
            seen[t] = list(m.temperature)
        elif t == "SYS_STATUS" and m.voltage_battery not in (0, 65535):
            seen[t] = m.voltage_battery
        return len(seen) == 3

    # The windings warm while we listen: read /status before and after, and require each
    # MAVLink temperature inside that bracket (± 1.5 K for the integer rounding and the filter).
    st_before = http_status(http) if http is not None else None
    gcs.wait(telemetry, 5.0, "ESC_TELEMETRY_1_TO_4, ESC_TELEMETRY_5_TO_8 and SYS_STATUS voltage")
    temps = seen["ESC_TELEMETRY_1_TO_4"] + seen["ESC_TELEMETRY_5_TO_8"][:2]
    if not all(0 < t < 200 for t in temps):
        raise Failure(f"implausible motor temperatures {temps}")
    if any(seen["ESC_TELEMETRY_5_TO_8"][2:]):
        raise Failure(f"ESC_TELEMETRY_5_TO_8 slots 2-3 not zero: {seen['ESC_TELEMETRY_5_TO_8']}")
    volts = seen["SYS_STATUS"] / 1000.0
    if not 5.0 < volts < 60.0:
        raise Failure(f"implausible battery voltage {volts} V")
    if http is not None:
        # The same robot over HTTP: the winding temperatures and bus voltage must agree.
        st = http_status(http)
        before = [leg["winding_temp_c"] for leg in st_before["legs"]]
        http_temps = [leg["winding_temp_c"] for leg in st["legs"]]
        http_volts = st["power"]["bus_voltage_v"]

        def inside(t, a, b):
            return a is not None and b is not None and min(a, b) - 1.5 <= t <= max(a, b) + 1.5

        if len(http_temps) != 6 or len(before) != 6 or not all(
                inside(t, a, b) for t, a, b in zip(temps, before, http_temps)):
            raise Failure(f"ESC_TELEMETRY temperatures {temps} outside /status before {before} "
                          f"and after {http_temps}")
        if http_volts is None or abs(volts - http_volts) > 0.2:
            raise Failure(f"SYS_STATUS voltage {volts} V disagrees with /status {http_volts} V")
        print(f"ok telemetry agrees with HTTP /status ({http_temps[0]:.1f} degC, {http_volts:.2f} V)")
    print(f"ok telemetry: motor temperatures {temps} degC, battery {volts:.2f} V")

    # Walk, pause-and-stand, continue.
    gcs.set_mode(WALK, "DO_SET_MODE walk")
    r = gcs.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, SIT)
    gcs.expect(r, mavlink.MAV_RESULT_DENIED, "sit while walking (refused by the supervisor)")
    r = gcs.command(mavlink.MAV_CMD_DO_PAUSE_CONTINUE, 0)
    gcs.expect(r, mavlink.MAV_RESULT_ACCEPTED, "DO_PAUSE_CONTINUE(0)")
    gcs.wait_mode(REACTIVE_STAND, 3.0)
    r = gcs.command_until(mavlink.MAV_CMD_DO_PAUSE_CONTINUE, 1)
    gcs.expect(r, mavlink.MAV_RESULT_ACCEPTED, "DO_PAUSE_CONTINUE(1)")
    gcs.wait_mode(WALK, 3.0)

    if http is not None:
        manual_control(gcs, http)

    # Unknown and unsupported commands.
    r = gcs.command(31999)
    gcs.expect(r, mavlink.MAV_RESULT_UNSUPPORTED, "unknown command id 31999")
    r = gcs.command(mavlink.MAV_CMD_NAV_TAKEOFF)
    gcs.expect(r, mavlink.MAV_RESULT_UNSUPPORTED, "NAV_TAKEOFF")
    if not gcs.saw_text("cannot navigate", 2.0):
        raise Failure(f"no 'cannot navigate' STATUSTEXT for NAV_TAKEOFF; got {gcs.texts[-3:]}")

    # Parameters.
    params = gcs.param_list()
    print(f"ok param list: {len(params)} parameters")
    for name in ("RS_K_MEAN", "RS_K_DIFF", "RS_RATE_MAX", "RW_K_PHASE", "WALK_PERIOD", "FS_GCS_TIMEOUT"):
        if name not in params:
            raise Failure(f"parameter {name} missing from the list")
    k_mean = params["RS_K_MEAN"]
    new = round(k_mean + 0.25, 3)
    got = gcs.param_set("RS_K_MEAN", new)
    if abs(got - new) > 1e-6:
        raise Failure(f"PARAM_SET RS_K_MEAN {new}: answered {got}")
    print(f"ok param set RS_K_MEAN {k_mean} -> {got}")
    texts_before = len(gcs.texts)
    got = gcs.param_set("RS_K_MEAN", 1e6)
    if abs(got - new) > 1e-6:
        raise Failure(f"out-of-range PARAM_SET answered {got}, expected the unchanged {new}")
    if not gcs.saw_text("param set refused", 2.0, since=texts_before):
        raise Failure(f"no 'param set refused' STATUSTEXT for the refused set; got {gcs.texts[-3:]}")
    print(f"ok refused param set: RS_K_MEAN stays {got}, STATUSTEXT with the reason")
    gcs.param_set("RS_K_MEAN", k_mean)

    # Ground-station failsafe while walking (and steering with MANUAL_CONTROL).
    fs = 2.0
    got = gcs.param_set("FS_GCS_TIMEOUT", fs)
    if abs(got - fs) > 1e-6:
        raise Failure(f"FS_GCS_TIMEOUT set answered {got}")
    gcs.send_heartbeat()
    gcs.heartbeats_on = False
    silent_since = gcs.last_hb_sent
    # Keep steering the walk meanwhile: only HEARTBEATs count for the failsafe. And another
    # node (system id 2, a rover) heartbeats all along: only the ground station's count.
    gcs.manual = (300, 0)
    gcs.masker = mavutil.mavlink_connection(
        f"udpout:{gcs.host}:{gcs.port}", source_system=2, source_component=1,
        dialect="ardupilotmega",
    )
    gcs.wait_mode(REACTIVE_STAND, fs + 1.0 + 0.5)
    took = time.monotonic() - silent_since
    gcs.manual = None
    if took > fs + 1.0:
        raise Failure(f"pause-and-stand {took:.2f} s after the last heartbeat (limit {fs + 1.0} s)")
    if took < fs - 0.2:
        raise Failure(f"failsafe fired after {took:.2f} s, before FS_GCS_TIMEOUT {fs} s")
    if not any("GCS failsafe" in t for t in gcs.texts):
        raise Failure(f"no 'GCS failsafe' STATUSTEXT; got {gcs.texts[-5:]}")
    if http is not None:
        st = http_status(http)
        if not (st["paused"] and st["paused_behavior"] == "walk" and st["gcs"]["failsafe_active"]):
            raise Failure(
                f"/status after the failsafe: paused {st['paused']}, paused_behavior "
                f"{st['paused_behavior']}, gcs {st['gcs']}; expected a paused walk, failsafe active"
            )
        if st["gcs"]["connected"] or st["gcs"]["stations"] < 2:
            raise Failure(
                f"/status gcs {st['gcs']} while only the rover heartbeats: expected not "
                "connected, the rover listed"
            )
    gcs.masker.close()
    gcs.masker = None
    print(f"ok GCS failsafe: pause-and-stand {took:.2f} s after the last heartbeat, "
          "a rover heartbeating all along")
    gcs.heartbeats_on = True
    gcs.send_heartbeat()
    gcs.param_set("FS_GCS_TIMEOUT", params["FS_GCS_TIMEOUT"])
    # It was a pause (the walk is remembered), not a plain switch to reactive stand.
    r = gcs.command_until(mavlink.MAV_CMD_DO_PAUSE_CONTINUE, 1)
    gcs.expect(r, mavlink.MAV_RESULT_ACCEPTED, "DO_PAUSE_CONTINUE(1) after the failsafe")
    gcs.wait_mode(WALK, 3.0)

    # Garbage: still answering afterwards, and counted in SYS_STATUS errors_comm.
    comm0 = gcs.wait(lambda m: m.get_type() == "SYS_STATUS", 3.0, "SYS_STATUS").errors_comm
    garbage(gcs)
    r = gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    gcs.expect(r, mavlink.MAV_RESULT_ACCEPTED, "REQUEST_MESSAGE after garbage")
    gcs.wait(lambda m: m.get_type() == "AUTOPILOT_VERSION", 2.0, "AUTOPILOT_VERSION")
    gcs.wait(lambda m: m.get_type() == "HEARTBEAT", 2.0, "HEARTBEAT after garbage")
    comm1 = gcs.wait(lambda m: m.get_type() == "SYS_STATUS", 3.0, "SYS_STATUS").errors_comm
    if comm1 < comm0 + 60:
        raise Failure(f"SYS_STATUS errors_comm {comm0} -> {comm1} after 60+ garbage datagrams")
    print(f"ok server keeps answering after garbage datagrams (errors_comm {comm0} -> {comm1})")

    # Leave the robot as we found it.
    r = gcs.command_until(mavlink.MAV_CMD_DO_PAUSE_CONTINUE, 0)
    gcs.expect(r, mavlink.MAV_RESULT_ACCEPTED, "DO_PAUSE_CONTINUE(0)")
    # The pymavlink way api/mavlink.md documents (mode names from the installed map), and the
    # older SET_MODE message, answered by a COMMAND_ACK for DO_SET_MODE.
    r = gcs.send_until(lambda: gcs.m.set_mode("STAND"), mavlink.MAV_CMD_DO_SET_MODE)
    gcs.expect(r, mavlink.MAV_RESULT_ACCEPTED, "mavutil set_mode('STAND')")
    gcs.wait_mode(STAND, 3.0)
    r = gcs.send_until(
        lambda: gcs.m.mav.set_mode_send(
            gcs.target_system, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, SIT
        ),
        mavlink.MAV_CMD_DO_SET_MODE,
    )
    gcs.expect(r, mavlink.MAV_RESULT_ACCEPTED, "SET_MODE message sit")
    gcs.wait_mode(SIT, 3.0)
    r = gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    gcs.expect(r, mavlink.MAV_RESULT_ACCEPTED, "disarm")
    print(f"PASS mavlink interop in {time.monotonic() - t_start:.1f} s")


def encoder(key=None):
    """A pymavlink encoder not tied to a socket (GCS ids 255/190), signing with `key` if given."""
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 0
        # pymavlink's setup_signing default: 10 us units since 2015-01-01.
        mav.signing.timestamp = int((time.time() - 1420070400) * 100 * 1000)
    return mav


def arm_frame(mav, force_mavlink1=False):
    msg = mav.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    return bytes(msg.pack(mav, force_mavlink1=force_mavlink1))


def sys_status_errors(gcs):
    m = gcs.wait(lambda m: m.get_type() == "SYS_STATUS", 3.0, "a signed SYS_STATUS")
    return m.errors_count1


def run_signing(host, port, key_hex):
    """Against a server started with `mavlink.signing_key = key_hex`: pymavlink's signing and
    hexd's interoperate; MAVLink 1, unsigned, wrongly signed and replayed frames get no answer
    and are counted in SYS_STATUS errors_count1."""
    key = bytes.fromhex(key_hex)
    if len(key) != 32:
        raise Failure("--signing-key must be 64 hex characters")

    # An observer without a key: pymavlink then accepts signed and unsigned frames alike, so it
    # would see any answer, signed or not. Everything it sends is dropped by hexd before the
    # station table, so it must receive nothing at all: no ACK, no HEARTBEAT, no STATUSTEXT.
    plain = Gcs(host, port)
    plain.heartbeats_on = False
    rejected = []
    plain.send_heartbeat()
    plain.m.write(arm_frame(plain.m.mav))
    rejected.append("unsigned HEARTBEAT and COMMAND_LONG")
    plain.m.write(arm_frame(encoder(bytes(32))))
    rejected.append("COMMAND_LONG signed with a wrong key")
    plain.m.write(arm_frame(encoder(key), force_mavlink1=True))
    rejected.append("MAVLink 1 COMMAND_LONG")
    got = plain.poll(lambda m: True, 2.0)
    if got is not None:
        raise Failure(f"a station without the key received {got.get_type()}: {got}")
    print("ok unsigned, wrongly signed and MAVLink 1 frames: no answer, no telemetry")

    gcs = Gcs(host, port)
    # Reject anything unsigned or badly signed coming back, so every message we see is verified.
    gcs.m.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=lambda *_: False)
    gcs.send_heartbeat()
    hb = gcs.wait(lambda m: m.get_type() == "HEARTBEAT", 10.0, "a signed HEARTBEAT")
    if not hb.get_signed():
        raise Failure("HEARTBEAT is not signed")
    errors0 = sys_status_errors(gcs)
    if errors0 < 4:
        raise Failure(f"SYS_STATUS errors_count1 {errors0}, expected >= 4 rejected frames")
    print(f"ok signed HEARTBEAT and SYS_STATUS (errors_count1 {errors0})")
    r = gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    gcs.expect(r, mavlink.MAV_RESULT_ACCEPTED, "signed REQUEST_MESSAGE")
    gcs.wait(lambda m: m.get_type() == "AUTOPILOT_VERSION", 2.0, "AUTOPILOT_VERSION")

    # Signed commands reach the supervisor.
    gcs.arm("signed arm")
    r = gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    gcs.expect(r, mavlink.MAV_RESULT_ACCEPTED, "signed disarm")

    # Replay: the same signed frame twice; the second has an old timestamp for its stream.
    frame = bytes(
        gcs.m.mav.command_long_encode(
            1, 1, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 0, mavlink.MAVLINK_MSG_ID_HEARTBEAT,
            0, 0, 0, 0, 0, 0,
        ).pack(gcs.m.mav)
    )
    is_ack = lambda m: m.get_type() == "COMMAND_ACK" and m.command == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL  # noqa: E731
    gcs.m.write(frame)
    gcs.wait(is_ack, 3.0, "COMMAND_ACK for the original signed frame")
    gcs.m.write(frame)
    if gcs.poll(is_ack, 1.5) is not None:
        raise Failure("a replayed signed frame was answered")
    errors1 = sys_status_errors(gcs)
    if errors1 < errors0 + 1:
        raise Failure(f"SYS_STATUS errors_count1 {errors0} -> {errors1} after a replayed frame")
    print(f"ok replayed frame ignored (errors_count1 {errors0} -> {errors1})")
    print("PASS mavlink signing interop")


def percentile(xs, q):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(q * (len(xs) - 1))))]


def run_bench(gcs, n):
    gcs.send_heartbeat()
    hb = gcs.wait(lambda m: m.get_type() == "HEARTBEAT", 20.0, "the first HEARTBEAT")
    rows = []
    # Through the supervisor: DO_SET_MODE to the current mode (idempotent, answered by the loop).
    # Endpoint only: SET_MESSAGE_INTERVAL(HEARTBEAT, default), answered without the loop.
    for label, cmd, p1, p2 in (
        ("DO_SET_MODE (supervisor round trip)", mavlink.MAV_CMD_DO_SET_MODE,
         mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, hb.custom_mode),
        ("SET_MESSAGE_INTERVAL (endpoint only)", mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 0),
    ):
        lat, results = [], {}
        rng = random.Random(1)
        for _ in range(n):
            # An untimed random pause, so commands hit the 200 Hz loop at uniformly spread
            # phases instead of phase-locking to the cycle that answered the previous one.
            time.sleep(rng.uniform(0.0, 0.01))
            t0 = time.perf_counter()
            r = gcs.command(cmd, p1, p2)
            lat.append((time.perf_counter() - t0) * 1000.0)
            results[result_name(r)] = results.get(result_name(r), 0) + 1
        rows.append((label, statistics.median(lat), percentile(lat, 0.99), max(lat), results))
    for label, med, p99, mx, results in rows:
        print(f"{label}: n={n} median {med:.3f} ms, p99 {p99:.3f} ms, max {mx:.3f} ms, results {results}")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mavlink-port", type=int, required=True)
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument(
        "--http-port",
        type=int,
        help="the same server's HTTP port (no token): cross-check telemetry against /status",
    )
    ap.add_argument("--bench", type=int, metavar="N", help="measure command -> ACK latency N times")
    ap.add_argument(
        "--signing-key",
        metavar="HEX",
        help="only test signing against a server configured with this mavlink.signing_key",
    )
    args = ap.parse_args()
    gcs = Gcs(args.host, args.mavlink_port)
    try:
        if args.signing_key:
            run_signing(args.host, args.mavlink_port, args.signing_key)
        elif args.bench:
            run_bench(gcs, args.bench)
        else:
            http = f"http://{args.host}:{args.http_port}" if args.http_port else None
            run_test(gcs, http)
    except Failure as e:
        print(f"FAIL mavlink interop: {e}", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
