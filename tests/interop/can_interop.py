#!/usr/bin/env python3
"""CAN interop: python-can's `socketcand` interface + cantools against `hexd sim-drive`.

Prerequisite: a running `target/release/hexd sim-drive --config config/xrhex.toml
--listen 127.0.0.1:PORT`. Third-party peers only: python-can speaks socketcand, cantools decodes
and encodes with the vendor DBC, so this checks hexd's socketcand server *and* its CANSimple
wire format against independent implementations.

Steps (all bounded by --timeout, default 20 s):
1. decode a heartbeat of every one of the six axes (nodes 0..5) with cantools: all IDLE;
2. send Set_Axis_State(CLOSED_LOOP_CONTROL) to one axis (encoded by cantools) and keep
   feeding its watchdog with Set_Input_Pos at its own measured position; its heartbeat must
   change to 8 (CLOSED_LOOP_CONTROL) while the other axes stay IDLE;
3. send Set_Axis_State(IDLE) and see the heartbeat go back to 1.

Exit status 0 on success; non-zero with a message on stderr on any failure.
"""

import argparse
import logging
import time

import can
import cantools

from cansimple import AXES, CLOSED_LOOP_CONTROL, DBC, ENCODER, HEARTBEAT, IDLE, failer

fail = failer("can_interop")


class Watcher:
    """Reads the bus and keeps the latest decoded heartbeat and encoder estimate per node."""

    def __init__(self, bus: can.BusABC, db, deadline: float):
        self.bus, self.db, self.deadline = bus, db, deadline
        self.state = {}  # node -> Axis_State (int)
        self.error = {}  # node -> Axis_Error (int)
        self.pos = {}  # node -> Pos_Estimate (float, turns)
        self.frames = 0
        self.undecodable = 0

    def pump(self, timeout: float = 0.05) -> None:
        msg = self.bus.recv(timeout=timeout)
        while msg is not None:
            self.frames += 1
            if not msg.is_extended_id and not msg.is_error_frame:
                node, cmd = msg.arbitration_id >> 5, msg.arbitration_id & 0x1F
                if cmd in (HEARTBEAT, ENCODER) and node in AXES:
                    try:
                        sig = self.db.decode_message(
                            msg.arbitration_id, bytes(msg.data), decode_choices=False
                        )
                    except Exception as e:  # a frame the DBC cannot decode is a failure
                        self.undecodable += 1
                        fail(f"cantools cannot decode {msg}: {e}")
                    if cmd == HEARTBEAT:
                        self.state[node] = int(sig["Axis_State"])
                        self.error[node] = int(sig["Axis_Error"])
                    else:
                        self.pos[node] = float(sig["Pos_Estimate"])
            msg = self.bus.recv(timeout=0)

    def until(self, what: str, cond, feed=None) -> None:
        next_feed = 0.0
        while not cond():
            if time.monotonic() > self.deadline:
                fail(
                    f"timed out waiting for {what}; last states {self.state}, "
                    f"errors {self.error}, {self.frames} frames received"
                )
            if feed is not None and time.monotonic() >= next_feed:
                feed()
                next_feed = time.monotonic() + 0.05
            self.pump()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--channel", default="can0")
    ap.add_argument("--dbc", default=DBC)
    ap.add_argument("--axis", type=int, default=2, help="node id to arm (0..5)")
    ap.add_argument("--timeout", type=float, default=20.0, help="overall bound, s")
    args = ap.parse_args()
    # python-can warns about every element split across two TCP reads; that is normal.
    logging.getLogger("can.interfaces.socketcand").setLevel(logging.ERROR)
    if args.axis not in AXES:
        fail(f"--axis must be 0..5, got {args.axis}")
    deadline = time.monotonic() + args.timeout

    db = cantools.database.load_file(args.dbc)
    set_state = db.get_message_by_name(f"Axis{args.axis}_Set_Axis_State")
    set_pos = db.get_message_by_name(f"Axis{args.axis}_Set_Input_Pos")

    try:
        bus = can.Bus(
            interface="socketcand", host=args.host, port=args.port, channel=args.channel
        )
    except Exception as e:
        fail(f"python-can could not connect to socketcand at {args.host}:{args.port}: {e}")

    try:
        w = Watcher(bus, db, deadline)

        # 1. Heartbeats of all six axes, all IDLE at start.
        w.until("heartbeats of all six axes", lambda: all(n in w.state for n in AXES))
        if any(w.state[n] != IDLE for n in AXES):
            fail(f"expected every axis IDLE at start, got {w.state}")
        print(f"can_interop: heartbeats of axes 0..5 decoded, all IDLE ({w.frames} frames)")

        def send(message, signals):
            data = message.encode(signals)
            bus.send(
                can.Message(
                    arbitration_id=message.frame_id, data=data, is_extended_id=False
                )
            )

        def hold_position():
            # The simulated drives run with a watchdog: feed it with the axis' own position.
            send(
                set_pos,
                {"Input_Pos": w.pos.get(args.axis, 0.0), "Vel_FF": 0.0, "Torque_FF": 0.0},
            )

        # 2. Arm one axis; its heartbeat must say CLOSED_LOOP_CONTROL, the others stay IDLE.
        w.until("an encoder estimate of the axis", lambda: args.axis in w.pos)
        send(set_state, {"Axis_Requested_State": "CLOSED_LOOP_CONTROL"})
        w.state[args.axis] = None
        w.until(
            f"axis {args.axis} heartbeat CLOSED_LOOP_CONTROL (8)",
            lambda: w.state.get(args.axis) == CLOSED_LOOP_CONTROL,
            feed=hold_position,
        )
        others = {n: w.state[n] for n in AXES if n != args.axis}
        if any(s != IDLE for s in others.values()):
            fail(f"only axis {args.axis} was armed, but the others report {others}")
        print(f"can_interop: axis {args.axis} heartbeat changed to CLOSED_LOOP_CONTROL (8)")

        # 3. Disarm again.
        send(set_state, {"Axis_Requested_State": "IDLE"})
        w.state[args.axis] = None
        w.until(
            f"axis {args.axis} heartbeat IDLE (1)",
            lambda: w.state.get(args.axis) == IDLE,
        )
        print(f"can_interop: axis {args.axis} back to IDLE; OK ({w.frames} frames)")
    finally:
        bus.shutdown()


if __name__ == "__main__":
    main()
