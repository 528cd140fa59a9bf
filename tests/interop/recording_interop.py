#!/usr/bin/env python3
"""Recordings: a recording of `hexd serve --sim --record FILE` read back with the Python `mcap`
reader (the reader Foxglove's own tools are built on).

Drives the robot over HTTP (arm, stand, reactive stand, one refused command) and sends a
ground-station HEARTBEAT over MAVLink (the other link), stops the recording over HTTP, then
checks the file: the six channels with their schema names and encodings (`jsonschema` / `json`),
every schema valid JSON Schema-shaped JSON, message counts equal to what the server reported
and to the file's summary statistics, log times that increase, per-cycle topics once per cycle,
the HTTP commands with their answers, a MAVLink command, Foxglove Log events, and CAN frames in
both directions whose ids match the configured ODrive nodes. Every wait is bounded.
"""
import argparse
import json
import sys
import time
import urllib.error
import urllib.request

from mcap.reader import make_reader

EXPECTED = {
    "/hexd/observation": "hexd.Observation",
    "/hexd/targets": "hexd.Targets",
    "/hexd/telemetry": "hexd.Telemetry",
    "/hexd/command": "hexd.Command",
    "/hexd/events": "foxglove.Log",
    "/hexd/can": "hexd.CanFrame",
    "/hexd/imu": "hexd.Imu",
}


def fail(msg):
    sys.exit(f"recording_interop: {msg}")


def http(port, method, path, body=None):
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(f"http://127.0.0.1:{port}{path}", data=data, method=method)
    if data is not None:
        req.add_header("Content-Type", "application/json")
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, json.loads(r.read() or b"null")
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read() or b"null")


def wait_until(what, pred, limit_s):
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.05)
    fail(f"timed out waiting for {what}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--http-port", type=int, required=True)
    ap.add_argument("--mavlink-port", type=int, required=True)
    ap.add_argument("--file", required=True)
    a = ap.parse_args()
    port = a.http_port

    wait_until("standby", lambda: http(port, "GET", "/api/v1/status")[1]["state"] == "standby", 20)
    st, v = http(port, "GET", "/api/v1/recording")
    if st != 200 or not v["recording"] or v["file"] != a.file:
        fail(f"status at start: {st} {v}")

    # The MAVLink link: a ground-station heartbeat reaches the loop as a gcs_link command.
    from pymavlink import mavutil

    gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{a.mavlink_port}", source_system=255)
    for _ in range(3):
        gcs.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        time.sleep(0.2)

    st, _ = http(port, "PUT", "/api/v1/behavior", {"behavior": "stand"})
    if st != 409:
        fail(f"stand while disarmed answered {st}, expected 409")
    for path, body in [("/api/v1/arm", {"armed": True}), ("/api/v1/behavior", {"behavior": "stand"})]:
        st, v = http(port, "PUT", path, body)
        if st != 200:
            fail(f"PUT {path}: {st} {v}")
    time.sleep(2.0)
    st, v = http(port, "PUT", "/api/v1/behavior", {"behavior": "reactive_stand"})
    if st != 200:
        fail(f"reactive_stand: {st} {v}")
    time.sleep(1.0)
    # Recording again while one runs is refused.
    st, v = http(port, "POST", "/api/v1/recording", {"action": "start", "file": "x.mcap"})
    if st != 409:
        fail(f"second start answered {st} {v}, expected 409")
    st, done = http(port, "POST", "/api/v1/recording", {"action": "stop"})
    if st != 200 or done["recording"]:
        fail(f"stop: {st} {done}")
    print(f"recording: {done['messages']} messages, {done['bytes']} bytes, {done['dropped']} dropped")
    if done["dropped"] != 0:
        fail(f"dropped records at 200 Hz: {done}")

    with open(a.file, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            fail("no summary / statistics: the file was not finished")
        topics = {c.topic: c for c in summary.channels.values()}
        if set(topics) != set(EXPECTED):
            fail(f"channels {sorted(topics)}")
        for topic, name in EXPECTED.items():
            ch = topics[topic]
            sc = summary.schemas[ch.schema_id]
            if ch.message_encoding != "json" or sc.encoding != "jsonschema" or sc.name != name:
                fail(f"{topic}: {ch.message_encoding} {sc.encoding} {sc.name}")
            schema = json.loads(sc.data)
            if schema.get("type") != "object" or "properties" not in schema:
                fail(f"{topic}: schema is not an object schema")
        counts = {t: 0 for t in EXPECTED}
        last = {t: 0 for t in EXPECTED}
        commands, levels, directions, ids = [], set(), set(), set()
        for sc, ch, msg in reader.iter_messages(log_time_order=False):
            t = ch.topic
            counts[t] += 1
            if msg.log_time < last[t]:
                fail(f"{t}: log time went back {last[t]} -> {msg.log_time}")
            if t == "/hexd/observation" and msg.log_time == last[t]:
                fail("two observations at the same time")
            last[t] = msg.log_time
            v = json.loads(msg.data)
            if t == "/hexd/command":
                commands.append(v)
            elif t == "/hexd/events":
                levels.add(v["level"])
                ns = v["timestamp"]["sec"] * 1_000_000_000 + v["timestamp"]["nsec"]
                if ns != msg.log_time:
                    fail(f"event timestamp {ns} != log time {msg.log_time}")
            elif t == "/hexd/can":
                directions.add(v["direction"])
                ids.add(v["node_id"])
                if len(v["data"]) != v["dlc"]:
                    fail(f"frame {v}")
            elif t == "/hexd/observation":
                if len(v["legs"]) != 6 or any(l["freshness"] not in ("fresh", "stale", "lost") for l in v["legs"]):
                    fail(f"observation {v}")
    total = sum(counts.values())
    print("counts:", counts)
    if total != done["messages"] or total != summary.statistics.message_count:
        fail(f"{total} messages read, server said {done['messages']}, summary {summary.statistics.message_count}")
    per_cycle = {counts["/hexd/observation"], counts["/hexd/targets"], counts["/hexd/telemetry"]}
    if len(per_cycle) != 1:
        fail(f"per-cycle topics differ: {counts}")
    duration_s = (last["/hexd/observation"] - summary.statistics.message_start_time) / 1e9
    rate = counts["/hexd/observation"] / max(duration_s, 1e-9)
    if not 150 < rate < 250:
        fail(f"observation rate {rate:.1f} Hz over {duration_s:.2f} s, expected about 200")
    # Wall-clock log times (a serve recording): within a day of now.
    if abs(summary.statistics.message_start_time / 1e9 - time.time()) > 86400:
        fail("log times are not wall-clock times")
    if directions != {"rx", "tx"} or not ids >= {0, 1, 2, 3, 4, 5}:
        fail(f"can frames: directions {directions}, nodes {sorted(ids)}")
    if 2 not in levels:
        fail(f"no INFO event: levels {levels}")

    def find(name, source):
        return [c for c in commands if c["command"] == name and c["source"] == source]

    refused = [c for c in find("set_behavior", "http") if not c["accepted"]]
    if not refused or refused[0]["refusal"] != "denied" or not refused[0]["reason"]:
        fail(f"refused stand: {refused}")
    if not any(c["args"] == {"armed": True} and c["accepted"] for c in find("arm", "http")):
        fail("accepted arm missing")
    behaviors = [c["args"]["behavior"] for c in find("set_behavior", "http") if c["accepted"]]
    if behaviors != ["stand", "reactive_stand"]:
        fail(f"behaviors {behaviors}")
    if not find("gcs_link", "mavlink"):
        fail(f"no MAVLink command recorded: {[(c['command'], c['source']) for c in commands]}")
    print("recording_interop: ok")


if __name__ == "__main__":
    main()
