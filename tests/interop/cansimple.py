"""What the CAN interop scripts share: CANSimple ids and states (as in the vendor DBC), the six
axes, the DBC's path, and a failure exit."""

import os
import sys

HEARTBEAT = 0x01
ENCODER = 0x09
SET_INPUT_POS = 0x0C
IDLE = 1
CLOSED_LOOP_CONTROL = 8
AXES = range(6)
DBC = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "data",
                   "odrive-cansimple-0.6.10.dbc")


def failer(script: str):
    """A `fail(msg)` that prints `SCRIPT: FAIL: msg` to stderr and exits 1."""

    def fail(msg: str) -> "NoReturn":  # noqa: F821
        print(f"{script}: FAIL: {msg}", file=sys.stderr)
        sys.exit(1)

    return fail
