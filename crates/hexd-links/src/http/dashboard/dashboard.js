// hexd dashboard: live plots of the telemetry stream and buttons for the operator commands.
//
// Served from the binary by src/http/dashboard.rs. Talks only to this origin's /api/v1.
// Auth: the bearer token (http.token) is typed into the page and kept in sessionStorage (this
// tab only). EventSource cannot send an Authorization header, so the telemetry stream is read
// with fetch() and parsed here; the token never goes into a URL.
//
// window.hexdDashboard exposes the plots and a few counters for tests/interop/dashboard.py.
(() => {
  'use strict';

  const API = '/api/v1';
  const TOKEN_KEY = 'hexd.token';
  const RATE_HZ = 10;           // telemetry events per second
  const WINDOW_S = 60;          // plotted history
  const STALE_MS = 3000;        // no event for this long: reconnect
  const REQUEST_TIMEOUT_MS = 5000;
  const EVENTS_POLL_MS = 1000;
  const MAX_LOG = 200;
  const LEG_COLORS = ['#1f77b4', '#ff7f0e', '#2ca02c', '#d62728', '#9467bd', '#8c564b'];

  const $ = (id) => document.getElementById(id);
  const stats = { events: 0, lastTime: null, authorized: false, connected: false, errors: 0 };
  let token = sessionStorage.getItem(TOKEN_KEY) || '';
  let streamAbort = null;
  let tokenChanged = null; // resolves the wait of a stream refused with 401
  let legNames = null;
  let plots = null;
  let resizer = null;

  // ---- HTTP ------------------------------------------------------------------------------

  function headers(extra) {
    const h = Object.assign({}, extra);
    if (token) h.Authorization = 'Bearer ' + token;
    return h;
  }

  async function api(method, path, body) {
    const ctl = new AbortController();
    const timer = setTimeout(() => ctl.abort(), REQUEST_TIMEOUT_MS);
    const init = {
      method,
      cache: 'no-store',
      signal: ctl.signal,
      headers: headers(body === undefined ? {} : { 'content-type': 'application/json' }),
    };
    if (body !== undefined) init.body = JSON.stringify(body);
    try {
      const r = await fetch(API + path, init);
      let json = null;
      try { json = await r.json(); } catch (_) { /* not JSON */ }
      if (r.status === 401) needToken(json && json.message);
      return { ok: r.ok, status: r.status, body: json };
    } finally {
      clearTimeout(timer);
    }
  }

  function showMsg(text, cls) {
    const m = $('msg');
    m.textContent = text;
    m.className = cls || '';
  }

  async function command(label, method, path, body) {
    showMsg(label + '…');
    try {
      const r = await api(method, path, body);
      if (r.ok) {
        showMsg(label + ': done', 'ok');
        if (r.body && r.body.state) showState(r.body);
      } else {
        const why = r.body && r.body.message ? r.body.message : '';
        showMsg(`${label}: refused (${r.status}) ${why}`, 'error');
      }
      return r.ok;
    } catch (e) {
      showMsg(`${label}: ${e.name === 'AbortError' ? 'timed out' : e.message}`, 'error');
      return false;
    }
  }

  // ---- token -----------------------------------------------------------------------------

  function showToken() {
    $('token-state').textContent = token ? 'token set (this tab)' : 'no token';
  }

  function needToken(message) {
    stats.authorized = false;
    $('token-form').classList.add('needed');
    setConn('token required', 'conn-auth');
    if (message) showMsg('401: ' + message, 'error');
  }

  function setToken(value) {
    token = value;
    if (token) sessionStorage.setItem(TOKEN_KEY, token);
    else sessionStorage.removeItem(TOKEN_KEY);
    $('token').value = '';
    $('token-form').classList.remove('needed');
    showToken();
    // Reconnect the stream with the new token.
    if (tokenChanged) tokenChanged();
    if (streamAbort) streamAbort.abort();
  }

  // ---- telemetry stream (fetch + SSE parser) ---------------------------------------------

  function setConn(text, cls) {
    const c = $('conn');
    c.textContent = text;
    c.className = 'conn ' + cls;
  }

  const sleep = (ms) => new Promise((res) => setTimeout(res, ms));

  // Parse a text/event-stream body; calls onEvent(type, data) per event.
  async function readSse(body, onEvent) {
    const reader = body.getReader();
    const decoder = new TextDecoder();
    let buf = '';
    for (;;) {
      const { value, done } = await reader.read();
      if (done) return;
      buf += decoder.decode(value, { stream: true });
      // Normalise line ends, keeping a trailing CR that may be half of a CRLF.
      const keep = buf.endsWith('\r') ? '\r' : '';
      buf = (keep ? buf.slice(0, -1) : buf).replace(/\r\n?/g, '\n') + keep;
      let end;
      while ((end = buf.indexOf('\n\n')) >= 0) {
        const block = buf.slice(0, end);
        buf = buf.slice(end + 2);
        let type = 'message';
        const data = [];
        for (const line of block.split('\n')) {
          if (line === '' || line.startsWith(':')) continue;
          const colon = line.indexOf(':');
          const field = colon < 0 ? line : line.slice(0, colon);
          let val = colon < 0 ? '' : line.slice(colon + 1);
          if (val.startsWith(' ')) val = val.slice(1);
          if (field === 'event') type = val;
          else if (field === 'data') data.push(val);
        }
        if (data.length) onEvent(type, data.join('\n'));
      }
    }
  }

  async function streamLoop() {
    let backoff = 500;
    for (;;) {
      const ctl = new AbortController();
      streamAbort = ctl;
      let lastEvent = Date.now();
      const watchdog = setInterval(() => {
        if (Date.now() - lastEvent > STALE_MS) ctl.abort();
      }, 500);
      try {
        setConn(stats.connected ? 'reconnecting…' : 'connecting…', 'conn-off');
        const r = await fetch(`${API}/telemetry?rate_hz=${RATE_HZ}`, {
          headers: headers({ Accept: 'text/event-stream' }),
          cache: 'no-store',
          signal: ctl.signal,
        });
        if (r.status === 401) {
          let msg = null;
          try { msg = (await r.json()).message; } catch (_) { /* not JSON */ }
          clearInterval(watchdog);
          needToken(msg);
          // Wait for a new token (or retry now and then).
          await Promise.race([new Promise((res) => { tokenChanged = res; }), sleep(10000)]);
          tokenChanged = null;
          continue;
        }
        if (!r.ok) throw new Error('HTTP ' + r.status);
        stats.authorized = true;
        stats.connected = true;
        backoff = 500;
        setConn('live', 'conn-live');
        await readSse(r.body, (type, data) => {
          lastEvent = Date.now();
          if (type === 'snapshot') onSnapshot(JSON.parse(data));
        });
        setConn('stream ended', 'conn-off');
      } catch (e) {
        if (!ctl.signal.aborted) {
          stats.errors += 1;
          setConn('disconnected: ' + e.message, 'conn-off');
        }
      } finally {
        clearInterval(watchdog);
      }
      if (!ctl.signal.aborted || Date.now() - lastEvent > STALE_MS) {
        await sleep(backoff);
        backoff = Math.min(backoff * 2, 5000);
      }
    }
  }

  // ---- plots -----------------------------------------------------------------------------

  const data = { t: [], loss: [], temp: [], angle: [], copper: [], elec: [], energy: [] };
  let lastAngle = [];

  function axis(label) {
    return { label, size: 55, labelSize: 18 };
  }

  function xScale() {
    return { time: false, range: (u, min, max) => [Math.max(min, max - WINDOW_S), max + 1e-9] };
  }

  function plotWidth(el) {
    return Math.max(200, el.clientWidth);
  }

  function legSeries(unit, digits) {
    return legNames.map((name, k) => ({
      label: name,
      stroke: LEG_COLORS[k % LEG_COLORS.length],
      width: 1.5,
      value: (u, v) => (v == null ? '–' : v.toFixed(digits) + ' ' + unit),
    }));
  }

  const tSeries = { label: 't', value: (u, v) => (v == null ? '–' : v.toFixed(1) + ' s') };

  function makePlots() {
    const mk = (id, series, scales, axes) => {
      const el = $(id);
      return new uPlot({
        width: plotWidth(el),
        height: 220,
        scales: Object.assign({ x: xScale() }, scales),
        series: [tSeries, ...series],
        axes: [axis('t (s)'), ...axes],
        cursor: { drag: { x: false, y: false } },
        legend: { live: true },
      }, [[], ...series.map(() => [])], el);
    };
    const zeroUp = (u, min, max) => [0, Math.max(max * 1.1, 0.01)];
    // asinh: linear below 1 W, logarithmic above, so 0 W is on the axis (a log scale has no 0).
    const logW = $('power-log') ? $('power-log').checked : true;
    const wScale = (extra) => Object.assign(logW ? { distr: 4, asinh: 1 } : {}, extra);
    plots = {
      loss: mk('plot-loss', legSeries('W', 3), { y: wScale(logW ? { range: (u, min, max) => [0, Math.max(max * 1.5, 0.01)] } : { range: zeroUp }) }, [axis('W')]),
      temp: mk('plot-temp', legSeries('°C', 1), {}, [axis('°C')]),
      angle: mk('plot-angle', legSeries('°', 1), { y: { range: [-180, 180] } }, [axis('°')]),
      power: mk('plot-power', [
        { label: 'copper loss', stroke: '#d62728', width: 1.5, scale: 'W', value: (u, v) => (v == null ? '–' : v.toFixed(2) + ' W') },
        { label: 'electrical', stroke: '#1f77b4', width: 1.5, scale: 'W', value: (u, v) => (v == null ? '–' : v.toFixed(2) + ' W') },
        { label: 'energy', stroke: '#2ca02c', width: 1.5, scale: 'J', value: (u, v) => (v == null ? '–' : v.toFixed(1) + ' J') },
      ], { W: wScale({ auto: true }), J: { auto: true } }, [
        Object.assign(axis('W'), { scale: 'W' }),
        Object.assign(axis('J'), { scale: 'J', side: 1, grid: { show: false } }),
      ]),
    };
    window.hexdDashboard.plots = plots;
    if (!resizer) {
      resizer = new ResizeObserver(() => {
        for (const [key, p] of Object.entries(plots)) {
          p.setSize({ width: plotWidth($('plot-' + key)), height: 220 });
        }
      });
      resizer.observe($('plots'));
    }
  }

  function resetData(n) {
    for (const key of Object.keys(data)) data[key] = [];
    data.loss = Array.from({ length: n }, () => []);
    data.temp = Array.from({ length: n }, () => []);
    data.angle = Array.from({ length: n }, () => []);
    lastAngle = Array(n).fill(null);
  }

  function wrapDeg(rad) {
    const d = (rad * 180) / Math.PI;
    return ((((d + 180) % 360) + 360) % 360) - 180;
  }

  function record(s) {
    const n = s.legs.length;
    const names = s.legs.map((l) => l.name);
    const t = data.t;
    // A new set of legs, or time going back (the server restarted): start over.
    if (!legNames || legNames.join() !== names.join() || (t.length && s.time_s < t[t.length - 1])) {
      const rebuild = !legNames || legNames.join() !== names.join();
      legNames = names;
      resetData(n);
      if (rebuild) {
        if (plots) for (const p of Object.values(plots)) p.destroy();
        makePlots();
      }
    }
    data.t.push(s.time_s);
    s.legs.forEach((l, k) => {
      data.loss[k].push(l.copper_loss_w);
      data.temp[k].push(l.winding_temp_c);
      const a = wrapDeg(l.angle_rad);
      // Leave a gap where a turning leg wraps from +180 to -180 instead of a line across.
      data.angle[k].push(lastAngle[k] != null && Math.abs(a - lastAngle[k]) > 180 ? null : a);
      lastAngle[k] = a;
    });
    data.copper.push(s.power.copper_loss_w);
    data.elec.push(s.power.electrical_w);
    data.energy.push(s.power.energy_j);
    // Keep the window (plus a little, so the left edge is always filled).
    const cut = s.time_s - WINDOW_S - 1;
    let drop = 0;
    while (drop < t.length && t[drop] < cut) drop++;
    if (drop) {
      data.t.splice(0, drop);
      for (const arr of [...data.loss, ...data.temp, ...data.angle]) arr.splice(0, drop);
      for (const arr of [data.copper, data.elec, data.energy]) arr.splice(0, drop);
    }
    plots.loss.setData([data.t, ...data.loss]);
    plots.temp.setData([data.t, ...data.temp]);
    plots.angle.setData([data.t, ...data.angle]);
    plots.power.setData([data.t, data.copper, data.elec, data.energy]);
    // The legends show the latest values unless the cursor is over the plot.
    const last = data.t.length - 1;
    for (const p of Object.values(plots)) {
      if (!(p.cursor.left >= 0)) p.setLegend({ idx: last });
    }
  }

  // ---- state panel -----------------------------------------------------------------------

  function setText(id, text, cls) {
    const el = $(id);
    el.textContent = text;
    if (cls !== undefined) el.className = cls;
  }

  function showState(s) {
    setText('state', s.state, 'state-' + s.state);
    setText('behavior', s.behavior);
    setText('armed', s.armed ? 'yes' : 'no');
    setText('paused', s.paused ? `yes (${s.paused_behavior || '–'})` : 'no');
    const r = s.reactive;
    setText('reactive', `${r.converged ? 'converged' : 'not converged'}` +
      (r.converge_time_s != null ? ` in ${r.converge_time_s.toFixed(2)} s` : '') +
      `, ${r.reengagements} re-engaged, ${r.backoffs} backed off`);
    setText('copper', `${s.power.copper_loss_w.toFixed(3)} W (1 s avg ${s.power.copper_loss_w_avg.toFixed(3)} W)`);
    setText('electrical', `${s.power.electrical_w.toFixed(2)} W at ${s.power.bus_voltage_v.toFixed(1)} V`);
    setText('energy', `${s.power.energy_j.toFixed(1)} J (copper ${s.power.copper_energy_j.toFixed(1)} J)`);
    setText('walk', `speed ${s.walk_speed.toFixed(2)}, turn ${s.walk_turn.toFixed(2)}`);
    const att = s.attitude;
    const imu = s.imu || { source: 'none', freshness: 'lost' };
    const deg = (r) => ((r * 180) / Math.PI);
    const sgn = (v) => (v >= 0 ? '+' : '') + v.toFixed(1) + '°';
    setText('attitude', att
      ? `roll ${sgn(deg(att.roll_rad))}, pitch ${sgn(deg(att.pitch_rad))} (IMU ${imu.source}, ${imu.freshness}` +
        (imu.tilt_clock_factor < 1 ? `, tilt guard ×${imu.tilt_clock_factor.toFixed(2)}` : '') + ')'
      : `unknown (IMU ${imu.source}, ${imu.freshness})`, att && imu.freshness === 'fresh' ? '' : 'state-fault');
    const ground = $('horizon-ground');
    if (ground) {
      // The horizon tilts against the body's roll and moves down as the nose goes up.
      const r = att ? -deg(att.roll_rad) : 0;
      const y = att ? Math.max(-50, Math.min(50, deg(att.pitch_rad) * 1.2)) : 0;
      ground.setAttribute('transform', `rotate(${r.toFixed(1)}) translate(0 ${y.toFixed(1)})`);
      $('horizon-text').textContent = att ? `${sgn(deg(att.roll_rad))} / ${sgn(deg(att.pitch_rad))}` : 'no attitude';
    }
    setText('gcs', s.gcs.connected ? `connected (${s.gcs.stations})` : 'none' +
      (s.gcs.failsafe_active ? ', failsafe' : ''));
    setText('loop', `${s.loop.rate_hz.toFixed(0)} Hz, p99 ${s.loop.cycle_time_us_p99.toFixed(0)} µs, ${s.loop.overruns} overruns`);
    setText('faults', s.faults.length ? s.faults.join('; ') : 'none', s.faults.length ? 'state-fault' : '');
    setText('warnings', s.warnings.length ? s.warnings.join('; ') : 'none');
    for (const b of document.querySelectorAll('button[data-behavior]')) {
      b.setAttribute('aria-pressed', String(b.dataset.behavior === s.behavior));
    }
  }

  function onSnapshot(s) {
    stats.events += 1;
    stats.lastTime = s.time_s;
    record(s);
    showState(s);
  }

  // ---- event log -------------------------------------------------------------------------

  let lastEventId = null;

  async function pollEvents() {
    for (;;) {
      if (stats.authorized) {
        try {
          const q = lastEventId == null ? '' : `?since=${lastEventId}`;
          const r = await api('GET', '/events' + q);
          if (r.ok && r.body) addEvents(r.body.events);
        } catch (_) { /* the stream shows the connection state */ }
      }
      await sleep(EVENTS_POLL_MS);
    }
  }

  function addEvents(events) {
    const list = $('events');
    for (const e of events) {
      // A restarted server counts from 1 again.
      if (lastEventId != null && e.id <= lastEventId) list.textContent = '';
      lastEventId = e.id;
      const li = document.createElement('li');
      li.value = e.id;
      li.className = 'sev-' + e.severity;
      li.textContent = `${e.time_s.toFixed(2).padStart(8)} s  ${e.severity.padEnd(9)} ${e.text}`;
      list.prepend(li);
    }
    while (list.children.length > MAX_LOG) list.lastElementChild.remove();
  }

  // ---- controls --------------------------------------------------------------------------

  const pad = { want: { speed: 0, turn: 0 }, sent: { speed: 0, turn: 0 }, busy: false, active: false };

  function round2(v) {
    const r = Math.round(v * 100) / 100;
    return Math.abs(r) < 0.05 ? 0 : r; // dead zone around the centre
  }

  function showPad() {
    const { speed, turn } = pad.want;
    const dot = $('pad-dot');
    dot.style.left = ((1 - turn) / 2) * 100 + '%';
    dot.style.top = ((1 - speed) / 2) * 100 + '%';
    $('pad-value').textContent = `speed ${speed.toFixed(2)} · turn ${turn.toFixed(2)}` +
      (pad.active ? '' : ' (hold to walk, release stops)');
  }

  // Send the latest pad position, one request at a time, at most 10 per second.
  async function pumpPad() {
    if (pad.busy) return;
    const w = pad.want;
    if (w.speed === pad.sent.speed && w.turn === pad.sent.turn) return;
    pad.busy = true;
    const target = { speed: w.speed, turn: w.turn };
    try {
      const r = await api('PUT', '/walk', target);
      pad.sent = target;
      if (!r.ok) showMsg(`walk: refused (${r.status}) ${r.body && r.body.message ? r.body.message : ''}`, 'error');
      else showMsg(`walk: speed ${target.speed.toFixed(2)}, turn ${target.turn.toFixed(2)}`, 'ok');
    } catch (e) {
      showMsg('walk: ' + (e.name === 'AbortError' ? 'timed out' : e.message), 'error');
      pad.sent = target;
    } finally {
      setTimeout(() => { pad.busy = false; pumpPad(); }, 100);
    }
  }

  function padAt(ev) {
    const r = $('pad').getBoundingClientRect();
    const x = Math.min(1, Math.max(0, (ev.clientX - r.left) / r.width));
    const y = Math.min(1, Math.max(0, (ev.clientY - r.top) / r.height));
    pad.want = { speed: round2(1 - 2 * y), turn: round2(1 - 2 * x) };
    showPad();
    pumpPad();
  }

  function padRelease() {
    if (!pad.active) return;
    pad.active = false;
    $('pad').classList.remove('active');
    pad.want = { speed: 0, turn: 0 };
    showPad();
    pumpPad();
  }

  function wire() {
    $('token-form').addEventListener('submit', (ev) => {
      ev.preventDefault();
      setToken($('token').value.trim());
    });
    $('token-forget').addEventListener('click', () => setToken(''));
    $('arm').addEventListener('click', () => command('arm', 'PUT', '/arm', { armed: true }));
    $('disarm').addEventListener('click', () => command('disarm', 'PUT', '/arm', { armed: false }));
    for (const b of document.querySelectorAll('button[data-behavior]')) {
      b.addEventListener('click', () =>
        command(b.textContent.toLowerCase(), 'PUT', '/behavior', { behavior: b.dataset.behavior }));
    }
    $('pause').addEventListener('click', () => command('pause', 'POST', '/pause'));
    $('power-log').addEventListener('change', () => {
      if (!legNames) return;
      if (plots) for (const p of Object.values(plots)) p.destroy();
      makePlots();
    });
    $('resume').addEventListener('click', () => command('resume', 'POST', '/resume'));
    $('stop').addEventListener('click', () => {
      pad.want = { speed: 0, turn: 0 };
      pad.sent = { speed: NaN, turn: NaN }; // send even if it was 0 already
      showPad();
      pumpPad();
    });
    const p = $('pad');
    p.addEventListener('pointerdown', (ev) => {
      pad.active = true;
      p.classList.add('active');
      p.setPointerCapture(ev.pointerId);
      padAt(ev);
    });
    p.addEventListener('pointermove', (ev) => { if (pad.active) padAt(ev); });
    p.addEventListener('pointerup', padRelease);
    p.addEventListener('pointercancel', padRelease);
    p.addEventListener('lostpointercapture', padRelease);
  }

  window.hexdDashboard = { stats, plots: null };
  document.addEventListener('DOMContentLoaded', () => {
    wire();
    showToken();
    showPad();
    streamLoop();
    pollEvents();
  });
})();
