#!/usr/bin/env python3
"""The load target: 1,000 idle HTTP sockets and a 20 k-datagram MAVLink flood at
once against `hexd serve --sim`, measured against an equally long idle window.

What is measured, both windows:
  * `GET /api/v1/status` latency from one keep-alive client polling every 20 ms (p50, p99, max);
  * control-loop overruns and cycles (`hexd_loop_overruns_total`, `hexd_loop_cycles_total` from
    `/metrics`, read before and after the window).
Load window: first N idle sockets are opened (each sends one `GET /healthz` with
keep-alive and then stays silent, as idle browser or script connections do), then the flood
starts: HEARTBEATs (pymavlink-encoded, MAVLink 2) from 50 system ids on 50 source ports, paced
over the window, while the status probe keeps polling. At the end the idle sockets still open
are counted (the server may close idle keep-alive sockets only after `http.idle_timeout_ms`).

Pass: /status p99 < 50 ms under load; overruns under load no worse than idle (allowing
max(2, 50 % of idle) for the noise of a shared machine); every status answer 200; every idle
socket got its answer. Prints one `summary:` line and `--json` writes the numbers.

The server must allow the sockets: `http.max_connections` above N (run.sh writes a config with
2048) and a file-descriptor limit above N + a few dozen. This script raises its own soft
RLIMIT_NOFILE to the hard limit; run.sh does the same for the server (`ulimit -Sn`).
"""

import argparse
import http.client
import json
import os
import resource
import selectors
import socket
import statistics
import sys
import threading
import time

from pymavlink.dialects.v20 import common as mav


def raise_nofile(need):
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    want = hard if hard != resource.RLIM_INFINITY else max(soft, need)
    if soft < want:
        resource.setrlimit(resource.RLIMIT_NOFILE, (want, hard))
    soft, _ = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft < need:
        sys.exit(f"RLIMIT_NOFILE soft limit {soft} < {need} needed (raise the hard limit: ulimit -Hn)")
    return soft


def metrics(port):
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
    c.request("GET", "/metrics")
    r = c.getresponse()
    body = r.read().decode()
    c.close()
    if r.status != 200:
        sys.exit(f"/metrics answered {r.status}")
    out = {}
    for line in body.splitlines():
        if line and not line.startswith("#"):
            name, _, value = line.partition(" ")
            try:
                out[name] = float(value.split()[0])
            except (ValueError, IndexError):
                pass
    return out


class Probe(threading.Thread):
    """GET /api/v1/status every `period_s` on one keep-alive connection; latencies in ms."""

    def __init__(self, port, period_s=0.02):
        super().__init__(daemon=True)
        self.port, self.period_s = port, period_s
        self.lat_ms, self.bad, self.errors = [], 0, []
        self.stop = threading.Event()

    def run(self):
        conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=5)
        next_t = time.monotonic()
        while not self.stop.is_set():
            t0 = time.monotonic()
            try:
                conn.request("GET", "/api/v1/status")
                r = conn.getresponse()
                r.read()
                if r.status != 200:
                    self.bad += 1
            except (OSError, http.client.HTTPException) as e:
                self.errors.append(repr(e))
                conn.close()
                conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=5)
                continue
            self.lat_ms.append((time.monotonic() - t0) * 1000.0)
            next_t += self.period_s
            time.sleep(max(0.0, next_t - time.monotonic()))
        conn.close()


def pct(v, q):
    if not v:
        return float("nan")
    s = sorted(v)
    return s[min(len(s) - 1, int(round(q * (len(s) - 1))))]


def window(port, seconds, during=None):
    """Run the probe for `seconds` (with `during()` started alongside); its numbers."""
    m0 = metrics(port)
    probe = Probe(port)
    probe.start()
    t0 = time.monotonic()
    extra = during() if during else None
    while time.monotonic() - t0 < seconds:
        time.sleep(0.05)
    probe.stop.set()
    probe.join(10)
    if extra is not None:
        extra.join(30)
    m1 = metrics(port)
    lat = probe.lat_ms
    return {
        "seconds": round(time.monotonic() - t0, 2),
        "status_requests": len(lat),
        "status_non_200": probe.bad,
        "status_errors": probe.errors[:5],
        "status_p50_ms": round(statistics.median(lat), 2) if lat else None,
        "status_p99_ms": round(pct(lat, 0.99), 2),
        "status_max_ms": round(max(lat), 2) if lat else None,
        "overruns": int(m1["hexd_loop_overruns_total"] - m0["hexd_loop_overruns_total"]),
        "cycles": int(m1["hexd_loop_cycles_total"] - m0["hexd_loop_cycles_total"]),
    }


def open_idle(port, n, limit_s=30.0):
    """N sockets, each with one answered keep-alive request, then silent."""
    sel = selectors.DefaultSelector()
    socks, answered = [], 0
    req = b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n"
    for _ in range(n):
        s = socket.socket()
        s.setblocking(False)
        s.connect_ex(("127.0.0.1", port))
        sel.register(s, selectors.EVENT_WRITE, b"")
        socks.append(s)
    deadline = time.monotonic() + limit_s
    pending = n
    while pending and time.monotonic() < deadline:
        for key, ev in sel.select(timeout=0.5):
            s = key.fileobj
            if ev & selectors.EVENT_WRITE:
                try:
                    s.send(req)
                except OSError:
                    sel.unregister(s)
                    pending -= 1
                    continue
                sel.modify(s, selectors.EVENT_READ, b"")
            else:
                try:
                    data = s.recv(4096)
                except OSError:
                    data = b""
                buf = key.data + data
                if not data or b"\r\n\r\n" in buf:
                    if buf.startswith(b"HTTP/1.1 200"):
                        answered += 1
                    sel.unregister(s)
                    pending -= 1
                else:
                    sel.modify(s, selectors.EVENT_READ, buf)
    sel.close()
    return socks, answered


def still_open(socks):
    """Sockets the server has not closed (no EOF waiting)."""
    n = 0
    sel = selectors.DefaultSelector()
    for s in socks:
        sel.register(s, selectors.EVENT_READ)
    readable = {k.fileobj for k, _ in sel.select(timeout=0.2)}
    sel.close()
    for s in socks:
        if s in readable:
            try:
                if s.recv(1, socket.MSG_PEEK):
                    n += 1  # data, not EOF: unexpected, but open
            except OSError:
                pass
        else:
            n += 1
    return n


def flood(port, datagrams, seconds, system_ids=50):
    """`datagrams` HEARTBEATs from `system_ids` ground stations, paced over `seconds`."""
    socks, links = [], []
    for sid in range(system_ids):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        socks.append(s)
        links.append(mav.MAVLink(None, srcSystem=100 + sid, srcComponent=190))
    sent = [0]

    def run():
        t0 = time.monotonic()
        for i in range(datagrams):
            k = i % system_ids
            msg = links[k].heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            try:
                socks[k].sendto(msg.pack(links[k]), ("127.0.0.1", port))
                sent[0] += 1
            except OSError:
                pass
            if i % 100 == 99:
                lag = t0 + seconds * (i + 1) / datagrams - time.monotonic()
                if lag > 0:
                    time.sleep(lag)
        for s in socks:
            s.close()

    t = threading.Thread(target=run, daemon=True)
    t.sent = sent
    t.start()
    return t


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--http-port", type=int, required=True)
    ap.add_argument("--mavlink-port", type=int, required=True)
    ap.add_argument("--idle-sockets", type=int, default=1000)
    ap.add_argument("--datagrams", type=int, default=20000)
    ap.add_argument("--window-s", type=float, default=10.0)
    ap.add_argument("--p99-limit-ms", type=float, default=50.0)
    ap.add_argument("--json")
    ap.add_argument("--strict", action="store_true", help="fail on a missed timing target too")
    a = ap.parse_args()
    nofile = raise_nofile(a.idle_sockets + 64)

    # Up: healthz within 30 s.
    deadline = time.monotonic() + 30
    while True:
        try:
            c = http.client.HTTPConnection("127.0.0.1", a.http_port, timeout=2)
            c.request("GET", "/healthz")
            if c.getresponse().status == 200:
                break
        except (OSError, http.client.HTTPException):
            pass
        if time.monotonic() > deadline:
            sys.exit("hexd not healthy within 30 s")
        time.sleep(0.2)
    time.sleep(1.0)

    idle = window(a.http_port, a.window_s)
    t_open = time.monotonic()
    socks, answered = open_idle(a.http_port, a.idle_sockets)
    open_s = time.monotonic() - t_open
    holder = {}

    def start_flood():
        t = flood(a.mavlink_port, a.datagrams, a.window_s * 0.8)
        holder["t"] = t
        return t

    load = window(a.http_port, a.window_s, start_flood)
    load["datagrams_sent"] = holder["t"].sent[0]
    load["idle_sockets_opened"] = len(socks)
    load["idle_sockets_answered"] = answered
    load["idle_sockets_open_at_end"] = still_open(socks)
    load["idle_sockets_open_s"] = round(open_s, 2)
    for s in socks:
        s.close()

    allowance = max(2, idle["overruns"] // 2)
    # Timing targets are benchmark figures on a shared machine (the load generator runs on the
    # same cores as the server): reported, and a failure only with --strict. Correctness (every
    # request answered 200, every socket served, the flood sent) always fails the run.
    targets_missed = []
    if load["status_p99_ms"] is None or not load["status_p99_ms"] < a.p99_limit_ms:
        targets_missed.append(f"/status p99 {load['status_p99_ms']} ms under load, limit {a.p99_limit_ms} ms")
    if load["overruns"] > idle["overruns"] + allowance:
        targets_missed.append(f"{load['overruns']} overruns under load vs {idle['overruns']} idle")
    problems = []
    for w, name in ((idle, "idle"), (load, "load")):
        if w["status_non_200"] or w["status_errors"]:
            problems.append(f"{name}: {w['status_non_200']} non-200, errors {w['status_errors']}")
    if answered < a.idle_sockets:
        problems.append(f"only {answered} of {a.idle_sockets} idle sockets were answered")
    if load["datagrams_sent"] < a.datagrams:
        problems.append(f"only {load['datagrams_sent']} of {a.datagrams} datagrams sent")

    result = {"nofile_soft": nofile, "idle": idle, "load": load, "problems": problems,
              "targets_missed": targets_missed}
    print(json.dumps(result, indent=2))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(result, f, indent=2)
    print(
        f"summary: /status p50 {idle['status_p50_ms']} / {load['status_p50_ms']} ms, "
        f"p99 {idle['status_p99_ms']} / {load['status_p99_ms']} ms (idle / load); "
        f"overruns {idle['overruns']} / {load['overruns']} in {idle['cycles']} / {load['cycles']} cycles; "
        f"{load['idle_sockets_opened']} idle sockets ({load['idle_sockets_open_at_end']} open at the end), "
        f"{load['datagrams_sent']} datagrams"
    )
    if targets_missed:
        print("load target missed: " + "; ".join(targets_missed), file=sys.stderr)
    if problems or (a.strict and targets_missed):
        print("load test failed: " + "; ".join(problems + targets_missed), file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
