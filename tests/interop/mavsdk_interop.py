#!/usr/bin/env python3
"""MAVSDK (pip `mavsdk`, the native binding: its C++ library in the wheel, no mavsdk_server) as
the ground station of a real `hexd serve --sim`.

Usage:
    mavsdk_interop.py --mavlink-port PORT --http-port PORT

MAVSDK connects with `udpout://127.0.0.1:PORT` (hexd listens; MAVSDK's own socket takes an
ephemeral port, so nothing here has a fixed port). Every stock action is driven from a stand and
from a walk, and what hexd did is read back over HTTP `GET /api/v1/status`:

  * MAVSDK sees an ArduPilot ground rover (HEARTBEAT autopilot ARDUPILOTMEGA, type GROUND_ROVER);
  * arm / disarm; hold -> reactive stand (Rover HOLD, custom mode 4); kill -> disarmed at once;
    terminate -> emergency stop (fault, axes idle, disarmed) until a disarm; land -> sit (from a
    walk refused: stop first); return to launch, takeoff, goto, mission start and offboard ->
    refused, the behavior unchanged; set_current_speed -> the walk's speed, never a walk from a
    stand;
  * telemetry: battery voltage and attitude finite and within 5 % of /status, battery remaining
    -1 (unknown: hexd has no battery model), flight mode named for every stand (MANUAL sit, ACRO
    stand, HOLD reactive stand; the walks have no MAVSDK name: UNKNOWN), health.is_armable equal
    to /status `armable`, also when arming is not possible (a drive off the bus, a fault).

Every wait is bounded (asyncio.wait_for / deadlines); any failure exits 1 saying what was
expected.
"""

import argparse
import asyncio
import json
import math
import sys
import time
import urllib.error
import urllib.request

from mavsdk import Autopilot, ComponentType, LogLevel, Vehicle, log_subscribe
from mavsdk.asyncio import Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission import MissionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.offboard import VelocityNedYaw
from mavsdk.plugins.telemetry import FlightMode

# MAVSDK's flight mode for each behavior (its ArduPilot Rover table, flight_mode.cpp).
FLIGHT_MODE = {
    "sit": FlightMode.MANUAL,
    "stand": FlightMode.ACRO,
    "reactive_stand": FlightMode.HOLD,
    "walk": FlightMode.UNKNOWN,
    "reactive_walk": FlightMode.UNKNOWN,
}
ACTION_TIMEOUT_S = 10.0  # MAVSDK retries a command 3 times 0.5 s apart; hexd answers in a cycle
CHANGE_TIMEOUT_S = 8.0   # a behavior change shows in /status within a few cycles
TOL = 0.05               # telemetry vs /status


class Failure(Exception):
    pass


class Api:
    """hexd's HTTP API (the witness of what MAVLink did)."""

    def __init__(self, port):
        self.base = "http://127.0.0.1:%d/api/v1" % port

    def call(self, method, path, body=None):
        req = urllib.request.Request(
            self.base + path, method=method,
            data=None if body is None else json.dumps(body).encode(),
            headers={"content-type": "application/json"})
        try:
            with urllib.request.urlopen(req, timeout=5) as r:
                return json.load(r)
        except urllib.error.HTTPError as e:
            raise Failure("%s %s answered %d: %s" % (method, path, e.code, e.read()[:300]))

    def status(self):
        return self.call("GET", "/status")

    async def wait(self, what, pred, limit=CHANGE_TIMEOUT_S):
        deadline = time.monotonic() + limit
        s = None
        while time.monotonic() < deadline:
            s = await asyncio.to_thread(self.status)
            if pred(s):
                return s
            await asyncio.sleep(0.05)
        raise Failure("%s: not within %.0f s (state %s, behavior %s, armed %s, armable %s, "
                      "walk_speed %s)" % (what, limit, s and s["state"], s and s["behavior"],
                                          s and s["armed"], s and s.get("armable"),
                                          s and s.get("walk_speed")))

    async def behavior(self, name):
        await asyncio.to_thread(self.call, "PUT", "/behavior", {"behavior": name})
        return await self.wait("behavior %s" % name, lambda s: s["behavior"] == name)


def result_name(e):
    """The result enum name a MAVSDK plugin error carries (ActionError, MissionError, ...)."""
    r = getattr(e, "result", None)
    return r.name if r is not None else type(e).__name__


class Test:
    def __init__(self, system, api):
        self.sys = system
        self.api = api
        self.action = ActionAsync(system)
        self.tel = TelemetryAsync(system)
        self.mission = MissionAsync(system)
        self.offboard = OffboardAsync(system)
        self.rows = []

    # ---------------------------------------------------------------- plumbing

    async def call(self, what, coro):
        """Run one MAVSDK request, bounded; 'SUCCESS' or the name of the result it failed with."""
        try:
            await asyncio.wait_for(coro, ACTION_TIMEOUT_S)
            return "SUCCESS"
        except asyncio.TimeoutError:
            raise Failure("%s: MAVSDK did not return within %.0f s" % (what, ACTION_TIMEOUT_S))
        except Exception as e:  # the plugins' own error classes
            if getattr(e, "result", None) is None:
                raise
            return result_name(e)

    def row(self, start, action, got, expect, after):
        ok = got in expect
        self.rows.append((start, action, got, after))
        print("%-5s %-14s from %-14s -> %-22s now %s" % (
            "ok" if ok else "FAIL", action, start, got, after), flush=True)
        if not ok:
            raise Failure("%s from %s: MAVSDK result %s, expected %s" % (
                action, start, got, " or ".join(expect)))

    async def flight_mode_is(self, want, limit=5.0):
        deadline = time.monotonic() + limit
        fm = None
        while time.monotonic() < deadline:
            fm = await self.tel.flight_mode()
            if fm == want:
                return
            await asyncio.sleep(0.05)
        raise Failure("MAVSDK flight mode %r, expected %r" % (fm, want))

    async def armable_agrees(self, limit=5.0):
        """MAVSDK's health.is_armable (SYS_STATUS PREARM_CHECK, 1 Hz) equals /status armable."""
        deadline = time.monotonic() + limit
        while True:
            s = await asyncio.to_thread(self.api.status)
            h = await self.tel.health()
            if h.is_armable == s["armable"]:
                return s["armable"]
            if time.monotonic() > deadline:
                raise Failure("MAVSDK is_armable %s, /status armable %s (state %s)" % (
                    h.is_armable, s["armable"], s["state"]))
            await asyncio.sleep(0.1)

    async def latest(self, what, read, ok, limit=5.0):
        """MAVSDK's latest `what` once `ok` holds for it (it has none before the first message
        arrived: NaN), bounded."""
        deadline = time.monotonic() + limit
        while True:
            v = await read()
            if ok(v):
                return v
            if time.monotonic() > deadline:
                raise Failure("MAVSDK %s still %r after %.0f s" % (what, v, limit))
            await asyncio.sleep(0.1)

    async def check_telemetry(self):
        """Battery, attitude, flight mode and health against /status."""
        s = await asyncio.to_thread(self.api.status)
        await self.flight_mode_is(FLIGHT_MODE[s["behavior"]])
        b = await self.latest("battery", self.tel.battery, lambda b: math.isfinite(b.voltage_v))
        v = s["power"]["bus_voltage_v"]
        if not (math.isfinite(b.voltage_v) and abs(b.voltage_v - v) <= TOL * v):
            raise Failure("MAVSDK battery %.3f V, /status %.3f V" % (b.voltage_v, v))
        if b.remaining_percent != -1:
            raise Failure("battery remaining %r: hexd reports -1 (unknown)" % b.remaining_percent)
        if s["attitude"] is None:
            raise Failure("/status has no attitude on the simulator")
        await self.latest("attitude", self.tel.attitude_euler,
                          lambda e: math.isfinite(e.roll_deg) and math.isfinite(e.yaw_deg))
        # A walking body pitches and rolls with every stride, and the two reads are never at
        # the same instant (ATTITUDE comes at 10 Hz): compare the means of 1.5 s of both.
        ours, theirs = [], []
        for _ in range(30):
            e = await self.tel.attitude_euler()
            a = (await asyncio.to_thread(self.api.status))["attitude"]
            theirs.append((e.roll_deg, e.pitch_deg, e.yaw_deg))
            ours.append(tuple(math.degrees(a[k]) for k in ("roll_rad", "pitch_rad", "yaw_rad")))
            await asyncio.sleep(0.05)
        means = []
        for i, name in enumerate(("roll", "pitch", "yaw")):
            if not all(math.isfinite(t[i]) for t in theirs):
                raise Failure("MAVSDK %s not finite: %r" % (name, [t[i] for t in theirs]))
            deg = sum(t[i] for t in theirs) / len(theirs)
            want = sum(o[i] for o in ours) / len(ours)
            # 5 % of the angle, and at least half a degree: a standing body's angles are near
            # zero, and a tenth of a second of stride is in the means' difference.
            if abs(deg - want) > max(TOL * abs(want), 0.5):
                raise Failure("MAVSDK mean %s %.2f deg, /status %.2f deg" % (name, deg, want))
            means.append(deg)
        e_roll, e_pitch, e_yaw = means
        armable = await self.armable_agrees()
        print("ok    telemetry in %-14s %.2f V (status %.2f V), roll %.2f pitch %.2f yaw %.1f "
              "deg, flight mode %s, is_armable %s" % (
                  s["behavior"], b.voltage_v, v, e_roll, e_pitch, e_yaw,
                  FLIGHT_MODE[s["behavior"]].name, armable), flush=True)

    # ---------------------------------------------------------------- states

    async def disarmed(self):
        s = await asyncio.to_thread(self.api.status)
        if s["state"] == "fault" or s["armed"]:
            got = await self.call("disarm", self.action.disarm())
            if got != "SUCCESS":
                raise Failure("disarm to reset: %s" % got)
        return await self.api.wait("standby", lambda s: s["state"] == "standby")

    async def standing(self):
        s = await asyncio.to_thread(self.api.status)
        if not s["armed"]:
            await self.disarmed()
            got = await self.call("arm", self.action.arm())
            if got != "SUCCESS":
                raise Failure("arm to set up a stand: %s" % got)
            await self.api.wait("armed", lambda s: s["armed"])
            s = await asyncio.to_thread(self.api.status)
        # No speed left over from an earlier row.
        await asyncio.to_thread(self.api.call, "PUT", "/walk", {"speed": 0.0, "turn": 0.0})
        if s["behavior"] != "stand":
            await self.api.behavior("stand")
            await asyncio.sleep(1.0)  # the open-loop stand-up lifts the body first
        await self.flight_mode_is(FlightMode.ACRO)

    async def walking(self, kind="walk"):
        await self.standing()
        await self.api.behavior(kind)
        await self.flight_mode_is(FlightMode.UNKNOWN)

    # ---------------------------------------------------------------- rows

    async def unchanged(self, start, action, coro, expect):
        """A request that must be refused and leave the behavior as it was."""
        before = await asyncio.to_thread(self.api.status)
        got = await self.call(action, coro)
        await asyncio.sleep(0.5)  # anything it did would show by now
        after = await asyncio.to_thread(self.api.status)
        self.row(start, action, got, expect, after["behavior"])
        if (after["behavior"], after["armed"]) != (before["behavior"], before["armed"]):
            raise Failure("%s changed %s/%s to %s/%s" % (
                action, before["behavior"], before["armed"], after["behavior"], after["armed"]))

    async def refused_everywhere(self, start):
        """Navigation: refused, never a behavior change (MAVSDK's ArduPilot path switches to
        GUIDED before takeoff and goto, and to AUTO to start a mission: hexd refuses those modes,
        so MAVSDK never sends the navigation command itself)."""
        denied = ("COMMAND_DENIED", "DENIED")  # ActionResult / MissionResult names
        await self.unchanged(start, "return_to_launch", self.action.return_to_launch(), denied)
        await self.unchanged(start, "takeoff", self.action.takeoff(), denied)
        await self.unchanged(start, "goto_location",
                             self.action.goto_location(47.397742, 8.545594, 488.0, 0.0), denied)
        await self.unchanged(start, "start_mission", self.mission.start_mission(), denied)
        await self.offboard.set_velocity_ned(VelocityNedYaw(0.5, 0.0, 0.0, 0.0))
        await self.unchanged(start, "offboard.start", self.offboard.start(), denied)

    async def run(self):
        api = self.api
        ap, veh = await self.sys.autopilot_type(), await self.sys.vehicle_type()
        if (ap, veh) != (Autopilot.ARDUPILOT, Vehicle.ROVER):
            raise Failure("MAVSDK sees autopilot %r vehicle %r, expected ARDUPILOT ROVER" % (ap, veh))
        print("ok    MAVSDK sees an ArduPilot rover", flush=True)

        # Disarmed: telemetry, and is_armable both ways (a drive off the bus: not armable).
        await api.wait("standby", lambda s: s["state"] == "standby", 20)
        await self.check_telemetry()
        await asyncio.to_thread(api.call, "POST", "/sim/fault",
                                {"fault": "offline", "leg": 2, "offline": True})
        await api.wait("not armable", lambda s: not s["armable"])
        if await self.armable_agrees():
            raise Failure("is_armable with a drive off the bus")
        got = await self.call("arm", self.action.arm())
        self.row("sit", "arm", got, ("COMMAND_DENIED",), "not armable: a drive off the bus")
        await asyncio.to_thread(api.call, "POST", "/sim/fault", {"fault": "clear"})
        await api.wait("armable again", lambda s: s["armable"], 10)
        if not await self.armable_agrees():
            raise Failure("not is_armable with every drive back")

        # arm / disarm.
        got = await self.call("arm", self.action.arm())
        s = await api.wait("armed", lambda s: s["armed"])
        self.row("sit", "arm", got, ("SUCCESS",), "armed, %s" % s["behavior"])
        await self.check_telemetry()
        await self.standing()
        await self.check_telemetry()
        got = await self.call("disarm", self.action.disarm())
        s = await api.wait("disarmed", lambda s: not s["armed"])
        self.row("stand", "disarm", got, ("SUCCESS",), "disarmed, %s" % s["behavior"])

        # From a stand and from each walk.
        for start in ("stand", "walk", "reactive_walk"):
            async def setup(start=start):
                if start == "stand":
                    await self.standing()
                else:
                    await self.walking(start)

            # set_current_speed: the walk's speed; from a stand it starts nothing.
            await setup()
            got = await self.call("set_current_speed", self.action.set_current_speed(0.2307))
            if start == "stand":
                await asyncio.sleep(1.5)
                s = await asyncio.to_thread(api.status)
                self.row(start, "set_current_speed", got, ("SUCCESS",), s["behavior"])
                if s["behavior"] != "stand" or s["walk_speed"] != 0:
                    raise Failure("a speed from a stand moved it: %s at %r" % (
                        s["behavior"], s["walk_speed"]))
            else:
                # 0.2307 m/s is half the default walk's nominal 0.461 m/s; /status reports the
                # ramped speed command (lower while heat slows the walk).
                s = await api.wait("walking at half speed",
                                   lambda s: abs(s["walk_speed"] - 0.5) <= TOL * 0.5, 15)
                self.row(start, "set_current_speed", got, ("SUCCESS",),
                         "%s at %.3f" % (s["behavior"], s["walk_speed"]))
                await self.check_telemetry()

            # Navigation: refused, nothing changes (the walk keeps its speed).
            await self.refused_everywhere(start)

            # hold: stop and stand (Rover HOLD = reactive stand).
            await setup()
            got = await self.call("hold", self.action.hold())
            s = await api.wait("hold", lambda s: s["behavior"] == "reactive_stand")
            self.row(start, "hold", got, ("SUCCESS",), s["behavior"])
            await self.check_telemetry()

            # land: sit from a stand; from a walk refused (sitting mid-stride drops the body).
            await setup()
            if start == "stand":
                got = await self.call("land", self.action.land())
                s = await api.wait("land", lambda s: s["behavior"] == "sit")
                self.row(start, "land", got, ("SUCCESS",), s["behavior"])
                await self.check_telemetry()
            else:
                await self.unchanged(start, "land", self.action.land(), ("COMMAND_DENIED",))

            # kill: disarmed at once.
            await setup()
            got = await self.call("kill", self.action.kill())
            s = await api.wait("killed", lambda s: not s["armed"] and s["state"] == "standby")
            self.row(start, "kill", got, ("SUCCESS",), "%s, %s" % (s["state"], s["behavior"]))

            # terminate: emergency stop; not armable until a disarm clears it.
            await setup()
            got = await self.call("terminate", self.action.terminate())
            s = await api.wait("terminated", lambda s: not s["armed"] and s["state"] == "fault")
            self.row(start, "terminate", got, ("SUCCESS",), "%s, armed %s" % (s["state"], s["armed"]))
            if await self.armable_agrees():
                raise Failure("is_armable after a flight termination")
            got = await self.call("arm", self.action.arm())
            self.row("fault", "arm", got, ("COMMAND_DENIED",), "still in fault")
            await self.disarmed()
            # The drives clear the latched emergency stop on the disarm's Clear_Errors.
            await api.wait("armable after the disarm", lambda s: s["armable"])
            if not await self.armable_agrees():
                raise Failure("not is_armable after the disarm that clears the termination")

            # disarm: the axes idle (a warning says the body drops).
            await setup()
            got = await self.call("disarm", self.action.disarm())
            s = await api.wait("disarmed", lambda s: not s["armed"])
            self.row(start, "disarm", got, ("SUCCESS",), "%s, %s" % (s["state"], s["behavior"]))

        print("mavsdk_interop: all %d rows passed" % len(self.rows), flush=True)


async def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mavlink-port", type=int, required=True)
    ap.add_argument("--http-port", type=int, required=True)
    ap.add_argument("--host", default="127.0.0.1")
    a = ap.parse_args()

    def log(level, msg, file, line):
        # MAVSDK logs hexd's STATUSTEXTs at debug level ("MAVLink: warning: ..."): show those
        # and MAVSDK's own warnings, not its chatter.
        if level >= LogLevel.WARN or msg.startswith("MAVLink:"):
            print("   mavsdk: %s" % msg, flush=True)
        return True

    log_subscribe(log)
    api = Api(a.http_port)
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mavsdk:
        await mavsdk.add_any_connection("udpout://%s:%d" % (a.host, a.mavlink_port))
        system = await asyncio.wait_for(mavsdk.first_autopilot(timeout_s=15.0), 20.0)
        if system is None:
            raise Failure("MAVSDK found no autopilot within 15 s")
        await Test(system, api).run()


if __name__ == "__main__":
    try:
        asyncio.run(main())
    except Failure as e:
        sys.exit("FAIL: %s" % e)
