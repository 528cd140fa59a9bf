#!/usr/bin/env python3
"""The MAVLink IMU path end to end: `hexd serve --sim --imu-source mavlink:udp:127.0.0.1:IN
--imu-stream udp:127.0.0.1:RELAY` on a slope, with this script as the wire between the two.

The simulator sends its IMU (ATTITUDE_QUATERNION and ATTITUDE of the plant's truth) to RELAY;
this script forwards every datagram to IN, where hexd's IMU receiver listens, and keeps the
attitude it forwarded. pymavlink, as a ground station on hexd's MAVLink port, reads what hexd
then reports. Checks (every wait bounded):
  * ATTITUDE reaches pymavlink at >= 10 Hz, and ATTITUDE_QUATERNION too (asked for at 20 Hz
    with SET_MESSAGE_INTERVAL, as a HUD does; the default is 10 Hz);
  * each ATTITUDE is within 2 deg (roll and pitch) of what the simulator's IMU sent last before
    it; the body stands tilted on the slope (|pitch| > 3 deg), so the check is not about zeros;
  * /api/v1/status says imu fresh with the same attitude;
  * when the relay stops forwarding, hexd says "IMU lost" (STATUSTEXT to pymavlink and a warning
    in /status) within 0.5 s of the last forwarded datagram, and ATTITUDE stops;
  * forwarding again brings "IMU fresh again" and ATTITUDE back.
Prints the measured rate, the largest error and the time to the lost warning.
"""

import argparse
import json
import math
import os
import socket
import sys
import threading
import time
import urllib.request

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402


def fail(msg):
    sys.exit(f"imu_interop: FAIL: {msg}")


def status(port):
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/v1/status", timeout=5) as r:
        return json.loads(r.read())


class Relay:
    """Forward the simulator's IMU datagrams from RELAY to IN while `on`; remember the last
    attitude forwarded (decoded with pymavlink) and when."""

    def __init__(self, listen_port, to_port):
        self.rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.rx.bind(("127.0.0.1", listen_port))
        self.rx.settimeout(0.05)
        self.to = ("127.0.0.1", to_port)
        self.on = True
        self.stop = False
        self.last_sent = None  # monotonic time of the last forwarded datagram
        self.history = []  # (monotonic time, roll, pitch) of forwarded ATTITUDE messages
        self.mav = mavutil.mavlink.MAVLink(None)
        self.mav.robust_parsing = True
        self.lock = threading.Lock()
        threading.Thread(target=self.run, daemon=True).start()

    def run(self):
        while not self.stop:
            try:
                data, _ = self.rx.recvfrom(2048)
            except socket.timeout:
                continue
            if not self.on:
                continue
            self.rx.sendto(data, self.to)
            now = time.monotonic()
            with self.lock:
                self.last_sent = now
                for m in self.mav.parse_buffer(data) or []:
                    if m.get_type() == "ATTITUDE":
                        self.history.append((now, m.roll, m.pitch))

    def sent_before(self, t):
        with self.lock:
            older = [h for h in self.history if h[0] <= t]
        return older[-1] if older else None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--mavlink-port", type=int, required=True)
    ap.add_argument("--http-port", type=int, required=True)
    ap.add_argument("--relay-port", type=int, required=True, help="where --imu-stream sends")
    ap.add_argument("--imu-port", type=int, required=True, help="where imu.source listens")
    a = ap.parse_args()

    relay = Relay(a.relay_port, a.imu_port)
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        s = status(a.http_port)
        if s["imu"]["freshness"] == "fresh" and s["state"] == "standby":
            break
        time.sleep(0.2)
    else:
        fail(f"imu not fresh within 20 s: {s['imu']}")
    if not s["imu"]["source"].startswith("mavlink:udp:"):
        fail(f"imu.source is {s['imu']['source']}")

    gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{a.mavlink_port}", source_system=255,
                                     dialect="ardupilotmega")
    gcs.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    # A HUD asks for its attitude faster than the 10 Hz default, as a ground station does.
    for msg_id in (mavutil.mavlink.MAVLINK_MSG_ID_ATTITUDE, mavutil.mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION):
        gcs.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                  msg_id, 50000, 0, 0, 0, 0, 0)

    # Let the body settle on the slope, then sample 3 s of ATTITUDE.
    t_end = time.monotonic() + 4.0
    att, quat, worst = [], 0, 0.0
    last_hb = 0.0
    while time.monotonic() < t_end:
        if time.monotonic() - last_hb > 0.5:
            gcs.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            last_hb = time.monotonic()
        m = gcs.recv_match(type=["ATTITUDE", "ATTITUDE_QUATERNION"], blocking=True, timeout=0.2)
        if m is None:
            continue
        now = time.monotonic()
        if m.get_type() == "ATTITUDE_QUATERNION":
            if now > t_end - 3.0:
                quat += 1
            continue
        if now < t_end - 3.0:
            continue
        att.append((now, m.roll, m.pitch))
        ref = relay.sent_before(now)
        if ref is None:
            fail("ATTITUDE before the simulator's IMU sent anything")
        err = max(abs(math.degrees(m.roll - ref[1])), abs(math.degrees(m.pitch - ref[2])))
        worst = max(worst, err)
        if err > 2.0:
            fail(f"ATTITUDE roll {math.degrees(m.roll):.2f} pitch {math.degrees(m.pitch):.2f} deg against "
                 f"the IMU's roll {math.degrees(ref[1]):.2f} pitch {math.degrees(ref[2]):.2f} deg")
    rate = len(att) / 3.0
    print(f"ATTITUDE at {rate:.1f} Hz, ATTITUDE_QUATERNION at {quat / 3.0:.1f} Hz, largest error "
          f"against the simulator's IMU {worst:.3f} deg")
    if rate < 10.0 or quat / 3.0 < 10.0:
        fail(f"ATTITUDE {rate:.1f} Hz, ATTITUDE_QUATERNION {quat / 3.0:.1f} Hz: want >= 10 Hz")
    pitch_deg = math.degrees(att[-1][2])
    if abs(pitch_deg) < 3.0:
        fail(f"the body should stand tilted on the slope: pitch {pitch_deg:.2f} deg")
    s = status(a.http_port)
    if s["imu"]["freshness"] != "fresh" or abs(math.degrees(s["attitude"]["pitch_rad"]) - pitch_deg) > 2.0:
        fail(f"/status: {s['imu']} {s['attitude']}")

    # Stop the stream: the lost-IMU warning within 0.5 s.
    relay.on = False
    time.sleep(0.06)
    t_last = relay.last_sent
    lost_at = None
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline and lost_at is None:
        m = gcs.recv_match(type=["STATUSTEXT"], blocking=True, timeout=0.1)
        if m is not None and "IMU lost" in m.text:
            lost_at = time.monotonic()
    if lost_at is None:
        fail("no 'IMU lost' STATUSTEXT within 3 s of stopping the stream")
    delay = lost_at - t_last
    print(f"lost-IMU warning {delay:.3f} s after the last forwarded datagram")
    if delay > 0.5:
        fail(f"lost-IMU warning after {delay:.3f} s: want <= 0.5 s")
    s = status(a.http_port)
    if s["imu"]["freshness"] != "lost" or s["attitude"] is not None \
            or not any("IMU lost" in w for w in s["warnings"]):
        fail(f"/status after the loss: {s['imu']} {s['attitude']} {s['warnings']}")
    # No ATTITUDE while lost.
    gcs.recv_match(type=["ATTITUDE"], blocking=True, timeout=0.3)  # one already in flight
    if gcs.recv_match(type=["ATTITUDE"], blocking=True, timeout=0.5) is not None:
        fail("ATTITUDE sent while the IMU is lost")

    relay.on = True
    deadline = time.monotonic() + 3.0
    back = False
    while time.monotonic() < deadline and not back:
        m = gcs.recv_match(type=["STATUSTEXT"], blocking=True, timeout=0.1)
        back = m is not None and "IMU fresh again" in m.text
    if not back:
        fail("no 'IMU fresh again' within 3 s of the stream's return")
    if gcs.recv_match(type=["ATTITUDE"], blocking=True, timeout=1.0) is None:
        fail("no ATTITUDE after the IMU came back")
    relay.stop = True
    print("imu_interop: all passed")


if __name__ == "__main__":
    main()
