#!/usr/bin/env python3
"""Recordings survive a crash: `hexd serve --sim --record FILE` armed and standing is killed with
SIGKILL; `hexd record recover FILE OUT` then writes a finished file that the Python `mcap`
reader opens as Foxglove's tools do: `make_reader(...).get_summary()` and `iter_messages()`,
with the message count of the summary, and at most about the last second lost. Every wait is
bounded.
"""
import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request

from mcap.reader import make_reader


def fail(msg):
    sys.exit(f"recording_crash_interop: {msg}")


def free_port(kind):
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def http(port, method, path, body=None):
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(f"http://127.0.0.1:{port}{path}", data=data, method=method)
    if data is not None:
        req.add_header("Content-Type", "application/json")
    try:
        with urllib.request.urlopen(req, timeout=5) as r:
            return r.status, json.loads(r.read() or b"null")
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read() or b"null")
    except (urllib.error.URLError, ConnectionError, TimeoutError):
        return None, None


def wait_until(what, pred, limit_s):
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.1)
    fail(f"timed out waiting for {what}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--hexd", required=True)
    ap.add_argument("--config", required=True)
    ap.add_argument("--dir", required=True)
    a = ap.parse_args()
    raw = os.path.join(a.dir, "crash.mcap")
    out = os.path.join(a.dir, "crash-recovered.mcap")
    for p in (raw, out):
        if os.path.exists(p):
            os.remove(p)
    port = free_port(socket.SOCK_STREAM)
    mav = free_port(socket.SOCK_DGRAM)
    log = open(os.path.join(a.dir, "crash-serve.log"), "wb")
    proc = subprocess.Popen(
        [a.hexd, "serve", "--sim", "--config", a.config, "--record", raw,
         "--http-listen", f"127.0.0.1:{port}", "--mavlink-listen", f"127.0.0.1:{mav}"],
        stdout=log, stderr=subprocess.STDOUT)
    try:
        wait_until("standby", lambda: (http(port, "GET", "/api/v1/status")[1] or {}).get("state") == "standby", 30)
        st, v = http(port, "PUT", "/api/v1/arm", {"armed": True})
        if st != 200:
            fail(f"arm: {st} {v}")
        st, v = http(port, "PUT", "/api/v1/behavior", {"behavior": "stand"})
        if st != 200:
            fail(f"stand: {st} {v}")
        time.sleep(4.0)
        killed_ns = time.time_ns()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    # What SIGKILL left has no summary: the indexed reader cannot open it as it is.
    with open(raw, "rb") as f:
        try:
            broken = make_reader(f).get_summary() is None
        except Exception:
            broken = True
    if not broken:
        fail("the killed recording already had a summary: SIGKILL did not cut it short")
    r = subprocess.run([a.hexd, "record", "recover", raw, out], capture_output=True, timeout=60)
    if r.returncode != 0:
        fail(f"recover: {r.stderr.decode()}")
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            fail("the recovered file has no summary")
        n = 0
        newest = 0
        topics = set()
        for _schema, channel, message in reader.iter_messages():
            n += 1
            newest = max(newest, message.log_time)
            topics.add(channel.topic)
    if n != summary.statistics.message_count:
        fail(f"{n} messages read, the summary says {summary.statistics.message_count}")
    if n < 3000:
        fail(f"only {n} messages in 4 s of a 500 Hz loop")
    lost_s = (killed_ns - newest) / 1e9
    if lost_s > 1.6:
        fail(f"lost the last {lost_s:.2f} s")
    for t in ("/hexd/observation", "/hexd/targets", "/hexd/telemetry", "/hexd/command"):
        if t not in topics:
            fail(f"no {t} in the recovery")
    print(f"recording_crash_interop: SIGKILL after 4 s standing; recovered {n} messages, "
          f"the last {lost_s:.2f} s lost; get_summary() and iter_messages() agree")


if __name__ == "__main__":
    main()
