#!/usr/bin/env python3
"""MAVProxy module: learn a vehicle's mode names from the MAVLink standard modes protocol.

Stock MAVProxy names custom modes from pymavlink's built-in per-vehicle-type tables
(``mavutil.AP_MAV_TYPE_MODE_MAP``): a non-ArduPilot vehicle that reports MAV_TYPE_GROUND_ROVER
is shown with ArduPilot Rover's names, and ``mode NAME`` only accepts those. This module asks
every vehicle it hears for its modes (MAV_CMD_REQUEST_MESSAGE for AVAILABLE_MODES, id 435),
and once all ``number_modes`` have arrived installs them as the table for that vehicle type, so
the prompt, ``mode``, ``mode NAME`` and tab completion use the vehicle's own names. It knows
nothing about any particular vehicle: whatever answers AVAILABLE_MODES is served.

Load it with ``--load-module hexdmodes`` (with this folder on PYTHONPATH), or ``module load
hexdmodes`` at the prompt. ``hexdmodes`` prints the modes learned; ``hexdmodes refresh`` asks
again. A vehicle that does not answer keeps MAVProxy's built-in names (the module asks
``retries`` times, ``interval_s`` apart, then stays quiet). An AVAILABLE_MODES_MONITOR with a
new ``seq`` makes it ask again.

It also adds ``pause`` and ``resume``: MAV_CMD_DO_PAUSE_CONTINUE with param1 0 (stop the walk
in place and stand, the walk remembered) and 1 (walk on), the same as stock MAVProxy's ``long
DO_PAUSE_CONTINUE 0`` / ``1``. The vehicle's COMMAND_ACK (and its STATUSTEXT reason on a refusal)
shows at the prompt as usual.

Caveat: pymavlink keys the table by vehicle type, so two vehicles of the same type that
answer differently share the last answer.
"""

import time

from pymavlink import mavutil

from MAVProxy.modules.lib import mp_module

AVAILABLE_MODES_ID = 435


class _Vehicle:
    """What the module knows about one (system, component)."""

    def __init__(self, mav_type):
        self.mav_type = mav_type
        self.modes = {}  # mode_index -> (custom_mode, name)
        self.number_modes = None
        self.asked = 0
        self.last_ask = 0.0
        self.done = False
        self.monitor_seq = None


class HexdModesModule(mp_module.MPModule):
    def __init__(self, mpstate):
        super(HexdModesModule, self).__init__(mpstate, "hexdmodes", "mode names from AVAILABLE_MODES")
        self.retries = 5
        self.interval_s = 1.0
        self.vehicles = {}
        self.add_command("hexdmodes", self.cmd_hexdmodes, "modes learned from AVAILABLE_MODES",
                         ["refresh"])
        self.add_command("pause", self.cmd_pause, "pause-and-stand (DO_PAUSE_CONTINUE 0)")
        self.add_command("resume", self.cmd_resume, "resume the paused walk (DO_PAUSE_CONTINUE 1)")

    def _pause_continue(self, param1):
        if self.master is None:
            print("hexdmodes: no vehicle link")
            return
        self.master.mav.command_long_send(
            self.target_system, self.target_component,
            mavutil.mavlink.MAV_CMD_DO_PAUSE_CONTINUE, 0,
            param1, 0, 0, 0, 0, 0, 0)

    def cmd_pause(self, args):
        self._pause_continue(0)

    def cmd_resume(self, args):
        self._pause_continue(1)

    def cmd_hexdmodes(self, args):
        if args and args[0] == "refresh":
            for v in self.vehicles.values():
                self._restart(v)
            return
        if not self.vehicles:
            print("hexdmodes: no vehicle heard yet")
        for (sysid, compid), v in sorted(self.vehicles.items()):
            state = "complete" if v.done else "%u of %s" % (len(v.modes), v.number_modes)
            names = ", ".join("%u=%s" % cn for _, cn in sorted(v.modes.items()))
            print("hexdmodes: vehicle %u:%u type %u (%s): %s" % (sysid, compid, v.mav_type, state, names))

    def _restart(self, v):
        v.modes, v.number_modes, v.asked, v.last_ask, v.done = {}, None, 0, 0.0, False

    def _ask(self, key, v):
        v.asked += 1
        v.last_ask = time.monotonic()
        # param2 = 0: all modes.
        self.master.mav.command_long_send(
            key[0], key[1], mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
            AVAILABLE_MODES_ID, 0, 0, 0, 0, 0, 0)

    def _install(self, key, v):
        table = {custom: name for _, (custom, name) in v.modes.items()}
        mavutil.AP_MAV_TYPE_MODE_MAP[v.mav_type] = table
        v.done = True
        print("hexdmodes: vehicle %u modes: %s" % (key[0], ", ".join(
            "%s (%u)" % (name, custom) for custom, name in sorted(table.items()))))

    def mavlink_packet(self, m):
        mtype = m.get_type()
        key = (m.get_srcSystem(), m.get_srcComponent())
        if mtype == "HEARTBEAT":
            if m.type in (mavutil.mavlink.MAV_TYPE_GCS,) or \
                    m.autopilot == mavutil.mavlink.MAV_AUTOPILOT_INVALID:
                return
            v = self.vehicles.get(key)
            if v is None or v.mav_type != m.type:
                self.vehicles[key] = _Vehicle(m.type)
        elif mtype == "AVAILABLE_MODES":
            v = self.vehicles.get(key)
            if v is None or m.number_modes == 0 or not 1 <= m.mode_index <= m.number_modes:
                return
            name = m.mode_name
            if isinstance(name, bytes):
                name = name.decode("ascii", "replace")
            name = name.rstrip("\x00").strip().upper()
            if not name:
                return
            if v.number_modes != m.number_modes:
                v.modes, v.number_modes = {}, m.number_modes
            v.modes[m.mode_index] = (m.custom_mode, name)
            if len(v.modes) == v.number_modes and not v.done:
                self._install(key, v)
        elif mtype == "AVAILABLE_MODES_MONITOR":
            v = self.vehicles.get(key)
            if v is not None:
                if v.monitor_seq is not None and v.monitor_seq != m.seq:
                    self._restart(v)
                v.monitor_seq = m.seq

    def idle_task(self):
        if self.master is None:
            return
        now = time.monotonic()
        for key, v in self.vehicles.items():
            if not v.done and v.asked < self.retries and now - v.last_ask >= self.interval_s:
                self._ask(key, v)


def init(mpstate):
    """initialise module"""
    return HexdModesModule(mpstate)
