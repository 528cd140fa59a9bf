#!/usr/bin/env python3
"""The dashboard (`GET /`) in headless Chromium against `hexd serve --sim` with `http.token` set.

Chromium is driven over the Chrome DevTools Protocol (raw CDP over a websocket, with the
`websocket-client` package); clicks and typing are real input events at the elements' positions.

Prerequisite (tests/interop/run.sh starts it): `hexd serve --sim` on HTTP_PORT with `http.token`
= TOKEN.

Steps (every wait bounded; the whole run by --timeout, default 120 s):
1. without a token, the page and every asset it loads answer 200 with their content type
   (HTML, JavaScript, CSS) while the API answers 401;
2. the page loads, finds the stream refused (401) and says "token required"; no data flows;
3. typing the token and pressing "Use token" starts the stream: snapshots arrive and the plots
   move (the time axis advances and the copper-loss canvas is redrawn differently);
4. "Arm", then "Stand": the state reads active, the behavior stand, and the plotted copper loss
   settles at the open-loop standing cost (> 5 W);
5. "Reactive stand": the behavior changes and the plotted copper loss falls below 10 % of the
   standing cost (the server's /status agrees); the event log lists the transitions; the
   attitude readout (roll, pitch, IMU fresh) agrees with /status within 1° and the artificial
   horizon is drawn; a screenshot is written to --screenshot;
6. "Walk", then holding the pad's upper half walks forward (walk_speed > 0 in /status, no
   turn), releasing it stops (walk_speed back to 0), "Pause" and "Resume" pause and resume the
   walk, "Disarm" disarms;
7. no JavaScript exception and no Content-Security-Policy violation happened on the page.

Exit status 0 on success; non-zero with a message on stderr on any failure.
"""

import argparse
import base64
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request

import websocket

CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--remote-debugging-address=127.0.0.1",
    "--remote-debugging-port=0",
    "--window-size=1400,1000",
]


def fail(msg: str) -> None:
    raise SystemExit(f"dashboard: FAIL: {msg}")


def log(msg: str) -> None:
    print(f"dashboard: {msg}", flush=True)


def http(base: str, path: str, token: str | None = None, method: str = "GET", body=None):
    """(status, content type, body bytes) of one request."""
    headers = {}
    if token:
        headers["Authorization"] = f"Bearer {token}"
    data = None
    if body is not None:
        data = json.dumps(body).encode()
        headers["content-type"] = "application/json"
    req = urllib.request.Request(base + path, method=method, headers=headers, data=data)
    try:
        with urllib.request.urlopen(req, timeout=5) as r:
            return r.status, r.headers.get("content-type", ""), r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.headers.get("content-type", ""), e.read()


def wait_for(what: str, cond, limit: float, every: float = 0.1, detail=None):
    """Poll cond() until it returns a truthy value (returned) or `limit` seconds pass (fail,
    adding detail() to the message when given)."""
    deadline = time.monotonic() + limit
    last = None
    while time.monotonic() < deadline:
        last = cond()
        if last:
            return last
        time.sleep(every)
    extra = f"; {detail()}" if detail else ""
    fail(f"{what}: not within {limit} s (last: {last!r}){extra}")


class Cdp:
    """A minimal CDP client on one page target: commands with ids, events kept for checks."""

    def __init__(self, ws_url: str, timeout: float):
        self.ws = websocket.create_connection(ws_url, timeout=timeout, suppress_origin=True)
        self.next_id = 0
        self.events = []

    def call(self, method: str, params: dict | None = None, limit: float = 15.0) -> dict:
        self.next_id += 1
        my_id = self.next_id
        self.ws.send(json.dumps({"id": my_id, "method": method, "params": params or {}}))
        deadline = time.monotonic() + limit
        while time.monotonic() < deadline:
            self.ws.settimeout(max(0.05, deadline - time.monotonic()))
            try:
                msg = json.loads(self.ws.recv())
            except websocket.WebSocketTimeoutException:
                break
            if msg.get("id") == my_id:
                if "error" in msg:
                    fail(f"CDP {method}: {msg['error']}")
                return msg.get("result", {})
            if "method" in msg:
                self.events.append(msg)
        fail(f"CDP {method}: no answer within {limit} s")

    def eval(self, expr: str):
        r = self.call("Runtime.evaluate", {"expression": expr, "returnByValue": True,
                                           "awaitPromise": True})
        if "exceptionDetails" in r:
            fail(f"evaluating {expr!r}: {r['exceptionDetails']}")
        return r["result"].get("value")

    def click(self, selector: str) -> None:
        """A real mouse click at the centre of the element."""
        x, y = self.centre(selector)
        for kind in ("mousePressed", "mouseReleased"):
            self.call("Input.dispatchMouseEvent", {"type": kind, "x": x, "y": y,
                                                   "button": "left", "clickCount": 1})

    def centre(self, selector: str, fy: float = 0.5):
        r = self.eval(f"""(() => {{ const e = document.querySelector({json.dumps(selector)});
            if (!e) return null; e.scrollIntoView({{block: 'center'}});
            const r = e.getBoundingClientRect();
            return [r.left + r.width / 2, r.top + r.height * {fy}]; }})()""")
        if not r:
            fail(f"no element {selector}")
        return r

    def text(self, selector: str) -> str:
        return self.eval(f"document.querySelector({json.dumps(selector)}).textContent")

    def pump(self) -> None:
        """Read pending events (console, exceptions) without blocking long."""
        self.ws.settimeout(0.01)
        try:
            while True:
                msg = json.loads(self.ws.recv())
                if "method" in msg:
                    self.events.append(msg)
        except websocket.WebSocketTimeoutException:
            pass


def start_chromium(chromium: str, profile: str, limit: float):
    proc = subprocess.Popen([chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", "about:blank"],
                            stdout=subprocess.DEVNULL, stderr=open(os.path.join(profile, "..", "chromium.log"), "w"))
    port_file = os.path.join(profile, "DevToolsActivePort")

    def port():
        if proc.poll() is not None:
            fail(f"chromium exited with {proc.returncode} before it listened")
        try:
            with open(port_file) as f:
                line = f.readline().strip()
            return int(line) if line else None
        except (OSError, ValueError):
            return None

    devtools_port = wait_for("chromium's DevTools port", port, limit)

    def page_ws():
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{devtools_port}/json/list", timeout=2) as r:
                targets = json.load(r)
        except OSError:
            return None
        pages = [t for t in targets if t.get("type") == "page"]
        return pages[0]["webSocketDebuggerUrl"] if pages else None

    return proc, wait_for("chromium's page target", page_ws, limit)


def plot_state(cdp: Cdp, key: str):
    """(points, last time) of a plot's data as the page holds it."""
    return cdp.eval(f"""(() => {{ const p = window.hexdDashboard && window.hexdDashboard.plots;
        if (!p) return [0, null]; const t = p.{key}.data[0];
        return [t.length, t.length ? t[t.length - 1] : null]; }})()""")


def plotted_total_loss(cdp: Cdp, window_s: float):
    """Mean over the last window_s of the sum of the six plotted per-leg copper losses, W."""
    return cdp.eval(f"""(() => {{ const d = window.hexdDashboard.plots.loss.data, t = d[0];
        if (!t.length) return null; const t1 = t[t.length - 1]; let s = 0, n = 0;
        for (let i = t.length - 1; i >= 0 && t[i] >= t1 - {window_s}; i--) {{
            let tot = 0; for (let k = 1; k < d.length; k++) tot += d[k][i]; s += tot; n++; }}
        return n ? s / n : null; }})()""")


def canvas_digest(cdp: Cdp, key: str) -> str:
    return cdp.eval(f"window.hexdDashboard.plots.{key}.ctx.canvas.toDataURL('image/png')")


def run(args) -> None:
    base = f"http://127.0.0.1:{args.http_port}"
    token = args.token

    # 1. assets open, API closed
    status, ctype, page = http(base, "/")
    if status != 200 or not ctype.startswith("text/html"):
        fail(f"GET / without token: {status} {ctype}")
    want = {
        "/dashboard/dashboard.js": "text/javascript",
        "/dashboard/dashboard.css": "text/css",
        "/dashboard/vendor/uPlot.iife.min.js": "text/javascript",
        "/dashboard/vendor/uPlot.min.css": "text/css",
        "/dashboard/vendor/uPlot.LICENSE": "text/plain",
    }
    for path, kind in want.items():
        status, ctype, body = http(base, path)
        if status != 200 or not ctype.startswith(kind) or not body:
            fail(f"GET {path} without token: {status} {ctype!r}, expected 200 {kind}")
        if path.endswith(".js") or path.endswith(".css"):
            if path.encode() not in page:
                fail(f"the page does not load {path}")
    status, _, _ = http(base, "/api/v1/status")
    if status != 401:
        fail(f"GET /api/v1/status without token answered {status}, expected 401")
    log("page and assets open with their content types; API 401 without the token")

    tmp = tempfile.mkdtemp(prefix="hexd-dash-")
    profile = os.path.join(tmp, "profile")
    os.mkdir(profile)
    proc = None
    try:
        t_browser = time.monotonic()
        proc, ws_url = start_chromium(args.chromium, profile, 30)
        cdp = Cdp(ws_url, timeout=15)
        for domain in ("Page", "Runtime", "Log"):
            cdp.call(f"{domain}.enable")
        cdp.call("Emulation.setDeviceMetricsOverride",
                 {"width": 1400, "height": 1000, "deviceScaleFactor": 1, "mobile": False})
        cdp.call("Page.navigate", {"url": base + "/"})

        def page_msg():
            return f"the page says {cdp.text('#msg')!r}, state {cdp.text('#state')!r}, faults {cdp.text('#faults')!r}"

        wait_for("page load", lambda: cdp.eval("document.readyState") == "complete", 20)
        log(f"chromium up and page loaded in {time.monotonic() - t_browser:.1f} s")

        # 2. no token yet: refused, says so, no data
        wait_for("'token required'", lambda: "token required" in cdp.text("#conn"), 10)
        if cdp.eval("window.hexdDashboard.stats.events") != 0:
            fail("snapshots arrived without the token")
        log("without a token the page shows 'token required'")

        # 3. type the token, use it: data flows and the plots move
        cdp.click("#token")
        cdp.call("Input.insertText", {"text": token})
        cdp.click("#token-use")
        wait_for("stream live", lambda: cdp.text("#conn") == "live", 10)
        if cdp.eval("sessionStorage.getItem('hexd.token')") != token:
            fail("the token is not kept in sessionStorage")
        if cdp.eval("document.querySelector('#token').value") != "":
            fail("the token field still shows the token")
        wait_for("10 snapshots", lambda: cdp.eval("window.hexdDashboard.stats.events") >= 10, 10)
        n0, t0 = plot_state(cdp, "loss")
        img0 = canvas_digest(cdp, "loss")
        time.sleep(1.5)
        n1, t1 = plot_state(cdp, "loss")
        img1 = canvas_digest(cdp, "loss")
        if not (t0 is not None and t1 > t0 + 1.0 and n1 > n0):
            fail(f"plot did not move: {n0} points to t={t0}, then {n1} to t={t1}")
        if img0 == img1:
            fail("the copper-loss canvas did not change in 1.5 s")
        for key in ("temp", "angle", "power"):
            n, t = plot_state(cdp, key)
            if n < 10 or t is None:
                fail(f"plot {key} has {n} points")
        log(f"plots move: t {t0:.1f} → {t1:.1f} s, {n0} → {n1} points, canvas redrawn")

        # 4. arm, stand
        wait_for("standby", lambda: cdp.text("#state") == "standby", 15)
        cdp.click("#arm")
        wait_for("active", lambda: cdp.text("#state") == "active", 5, detail=page_msg)
        cdp.click("button[data-behavior=stand]")
        wait_for("behavior stand", lambda: cdp.text("#behavior") == "stand", 5, detail=page_msg)
        if cdp.eval("document.querySelector('button[data-behavior=stand]').getAttribute('aria-pressed')") != "true":
            fail("the stand button is not shown pressed")
        time.sleep(3.0)  # the stand-up ramp (1.5 s) and a settled hold
        p_stand = wait_for("standing copper loss > 5 W",
                           lambda: (p := plotted_total_loss(cdp, 1.0)) is not None and p > 5.0 and p, 5)
        log(f"armed and standing: plotted copper loss {p_stand:.2f} W")

        # 5. reactive stand: the behavior changes and the copper-loss plot falls
        cdp.click("button[data-behavior=reactive_stand]")
        wait_for("behavior reactive_stand", lambda: cdp.text("#behavior") == "reactive_stand", 5, detail=page_msg)
        t_rs = time.monotonic()
        p_rs = wait_for("plotted copper loss below 10 % of standing",
                        lambda: (p := plotted_total_loss(cdp, 0.5)) is not None and p < 0.1 * p_stand and p, 10)
        log(f"reactive stand: plotted copper loss {p_stand:.2f} → {p_rs:.3f} W in {time.monotonic() - t_rs:.1f} s")

        def status():
            return json.loads(http(base, "/api/v1/status", token)[2])

        s = wait_for("/status: reactive_stand below 10 % of standing",
                     lambda: (s := status())["behavior"] == "reactive_stand"
                     and s["power"]["copper_loss_w_avg"] < 0.1 * p_stand and s, 5, 0.2)
        log(f"/status agrees: 1 s mean copper loss {s['power']['copper_loss_w_avg']:.3f} W")
        wait_for("event log entries", lambda: cdp.eval("document.querySelectorAll('#events li').length") >= 2, 5)
        # The attitude: the page's roll/pitch readout agrees with /status within 1°, and the
        # horizon is drawn from it.
        def page_attitude():
            m = re.match(r"roll ([+-][0-9.]+)°, pitch ([+-][0-9.]+)° \(IMU (\S+), fresh", cdp.text("#attitude"))
            return m and (float(m.group(1)), float(m.group(2)), m.group(3))
        att = wait_for("attitude shown (IMU fresh)", page_attitude, 5)
        truth = status()["attitude"]
        for got, want, name in ((att[0], truth["roll_rad"], "roll"), (att[1], truth["pitch_rad"], "pitch")):
            if abs(got - math.degrees(want)) > 1.0:
                fail(f"dashboard {name} {got}° against /status {math.degrees(want):.2f}°")
        if "rotate(" not in (cdp.eval("document.getElementById('horizon-ground').getAttribute('transform')") or ""):
            fail("the artificial horizon is not drawn")
        log(f"attitude on the page: roll {att[0]:+.1f}°, pitch {att[1]:+.1f}° (IMU {att[2]})")
        time.sleep(2.0)  # a little of the low plateau in the picture
        shot = cdp.call("Page.captureScreenshot", {"format": "png", "captureBeyondViewport": True})
        os.makedirs(os.path.dirname(os.path.abspath(args.screenshot)), exist_ok=True)
        with open(args.screenshot, "wb") as f:
            f.write(base64.b64decode(shot["data"]))
        log(f"screenshot written to {args.screenshot}")

        # 6. walk with the pad, pause, resume, release, disarm
        cdp.click("button[data-behavior=walk]")
        wait_for("behavior walk", lambda: cdp.text("#behavior") == "walk", 5, detail=page_msg)
        x, y = cdp.centre("#pad", fy=0.15)
        cdp.call("Input.dispatchMouseEvent", {"type": "mousePressed", "x": x, "y": y, "button": "left",
                                              "clickCount": 1})

        wait_for("walking forward (walk_speed > 0.3)", lambda: status()["walk_speed"] > 0.3, 8, 0.2,
                 detail=page_msg)
        if not (s := status())["walk_turn"] == 0.0 or not cdp.text("#walk").startswith("speed"):
            fail(f"the pad's centre column should not turn: turn {s['walk_turn']}")
        cdp.call("Input.dispatchMouseEvent", {"type": "mouseReleased", "x": x, "y": y, "button": "left",
                                              "clickCount": 1})
        wait_for("pad released: walk_speed 0", lambda: status()["walk_speed"] == 0.0, 8, 0.2)
        cdp.click("#pause")
        wait_for("paused", lambda: status()["paused"] and cdp.text("#paused").startswith("yes"), 5, 0.2,
                 detail=page_msg)
        cdp.click("#resume")
        wait_for("resumed", lambda: not status()["paused"] and status()["behavior"] == "walk", 5, 0.2,
                 detail=page_msg)
        cdp.click("#disarm")
        wait_for("disarmed", lambda: cdp.text("#armed") == "no", 5, detail=page_msg)
        log("walk with the pad, release, pause, resume, disarm: ok")

        # 7. no exceptions or CSP violations
        cdp.pump()
        bad = []
        for e in cdp.events:
            m, p = e["method"], e.get("params", {})
            if m == "Runtime.exceptionThrown":
                bad.append(p["exceptionDetails"].get("exception", {}).get("description")
                           or p["exceptionDetails"].get("text"))
            elif m == "Log.entryAdded":
                text = p["entry"].get("text", "")
                if "Content Security Policy" in text or (p["entry"].get("level") == "error"
                                                         and p["entry"].get("source") != "network"):
                    bad.append(text)
            elif m == "Runtime.consoleAPICalled" and p.get("type") == "error":
                bad.append(" ".join(str(a.get("value", a.get("description"))) for a in p.get("args", [])))
        if bad:
            fail("errors on the page: " + " | ".join(bad))
        log("no JavaScript errors, no CSP violations")
        try:
            cdp.call("Browser.close", limit=5)
        except SystemExit:
            pass
    finally:
        if proc is not None:
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--http-port", type=int, required=True)
    ap.add_argument("--token", required=True)
    ap.add_argument("--screenshot", default="target/ci-artifacts/dashboard.png")
    ap.add_argument("--chromium", default=shutil.which("chromium") or "/usr/bin/chromium")
    args = ap.parse_args()
    t = time.monotonic()
    run(args)
    log(f"all passed in {time.monotonic() - t:.1f} s")


if __name__ == "__main__":
    try:
        main()
    except SystemExit as e:
        if e.code not in (0, None):
            print(e.code, file=sys.stderr)
            sys.exit(1)
        raise
