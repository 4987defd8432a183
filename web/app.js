// The cell's live twin in a browser: a top view like the paper's figure 6, the job's progress, and
// small live plots. Data: GET /status once per (re)connection and per job event, then the read-only
// /ws stream (the twin stream's JSON messages). Plain JavaScript, no framework, nothing downloaded.
'use strict';

(() => {
  const ROBOTS = ['G', 'W1', 'W2', 'W3', 'W4'];
  const JOINT_COLORS = ['#ff6b6b', '#ffd93d', '#6bcb77', '#4d96ff', '#c77dff', '#f4a261'];
  const HISTORY = 300;          // samples kept per plot
  const BACKOFF_MIN_MS = 500;
  const BACKOFF_MAX_MS = 10000;
  const STALE_MS = 3000;        // no telemetry this long: shown as stale
  const HEALTH_EVERY_MS = 5000;

  // ---------------------------------------------------------------------------------------------
  // State, fed by /status and the stream.
  const state = {
    connected: false,
    lastMessageAt: 0,
    beamLength: 8.0,
    dt: 0.1,
    timeScale: 1,
    mode: '?',
    controller: '',
    controllerFallback: '',
    fault: null,
    job: null,            // status.job
    plates: [],           // [{y, side, status}]
    plateCountKnown: 0,   // plates_total when plates' positions are unknown
    jobStepAtStatus: 0,
    loopStepAtStatus: null,
    loopStep: null,
    robots: new Map(),    // name -> {y, joints, state, link}
    coopWelder: null,     // name of the welder cooperating with G, or null
    lastJob: null,
    latency: [],          // step wall time, microseconds
    joints: new Map(),    // name -> [[6 joints] ...]
    messages: 0,
    reconnects: 0,
    statusNote: '',
  };
  for (const r of ROBOTS) {
    state.robots.set(r, { y: null, joints: [0, 0, 0, 0, 0, 0], state: 'unknown', link: false });
    state.joints.set(r, []);
  }

  const $ = (id) => document.getElementById(id);
  const push = (arr, v) => { arr.push(v); if (arr.length > HISTORY) arr.splice(0, arr.length - HISTORY); };
  const fmt = (v, d = 1) => (v == null || Number.isNaN(v) ? '–' : Number(v).toFixed(d));
  const fmtSeconds = (s) => {
    if (s == null || !Number.isFinite(s)) return '–';
    if (s < 60) return `${s.toFixed(1)} s`;
    return `${Math.floor(s / 60)} min ${Math.round(s % 60)} s`;
  };

  // ---------------------------------------------------------------------------------------------
  // /status: the job layout (plates' y and side) and everything the stream does not repeat.
  let statusInFlight = false;
  let statusAgain = false;

  async function fetchStatus() {
    if (statusInFlight) { statusAgain = true; return; }
    statusInFlight = true;
    try {
      const res = await fetch('status', { cache: 'no-store' });
      if (!res.ok) throw new Error(`HTTP ${res.status}`);
      applyStatus(await res.json());
    } catch (e) {
      state.statusNote = `status unavailable (${e.message})`;
    } finally {
      statusInFlight = false;
      if (statusAgain) { statusAgain = false; fetchStatus(); }
    }
  }

  function applyStatus(s) {
    state.statusNote = '';
    if (typeof s.beam_length === 'number') state.beamLength = s.beam_length;
    if (s.cell && typeof s.cell.beam_length === 'number') state.beamLength = s.cell.beam_length;
    if (s.cell && typeof s.cell.dt === 'number') state.dt = s.cell.dt;
    if (typeof s.dt === 'number') state.dt = s.dt;
    if (typeof s.time_scale === 'number') state.timeScale = s.time_scale;
    state.mode = s.state || state.mode;
    state.controller = s.controller || '';
    state.controllerFallback = s.controller_fallback || '';
    state.fault = s.fault || null;
    state.lastJob = s.last_job || null;
    state.job = s.job || null;
    state.loopStepAtStatus = state.loopStep;
    state.jobStepAtStatus = state.job ? state.job.step || 0 : 0;
    if (state.job && Array.isArray(state.job.plates)) {
      state.plates = state.job.plates.map((p) => ({
        y: Number(p.y), side: Number(p.side), status: p.status || 'pending',
      }));
    } else if (!state.job) {
      // Keep the finished job's plates on screen until the next one starts.
      if (state.plates.length && state.lastJob) state.plates.forEach((p) => { p.status = 'done'; });
    } else {
      state.plates = [];
    }
    state.plateCountKnown = state.job ? state.job.plates_total || 0 : 0;
    state.coopWelder = null;
    if (Array.isArray(s.robots)) {
      for (const r of s.robots) {
        const cur = state.robots.get(r.name);
        if (!cur) continue;
        if (typeof r.y === 'number') cur.y = r.y;
        if (Array.isArray(r.joints)) cur.joints = r.joints;
        cur.state = r.state || cur.state;
        cur.link = r.link === 'up' || r.link === true;
        if (r.name !== 'G' && r.program === 'weld') state.coopWelder = r.name;
      }
    }
    // The plate being worked on, when the status gives no per-plate status.
    renderPanel();
  }

  // ---------------------------------------------------------------------------------------------
  // The stream.
  let ws = null;
  let backoff = BACKOFF_MIN_MS;
  let reconnectTimer = null;

  function wsUrl() {
    const u = new URL('ws', window.location.href);
    u.protocol = u.protocol === 'https:' ? 'wss:' : 'ws:';
    return u.toString();
  }

  function connect() {
    reconnectTimer = null;
    setConn('connecting');
    let sock;
    try {
      sock = new WebSocket(wsUrl());
    } catch (e) {
      scheduleReconnect();
      return;
    }
    ws = sock;
    sock.onopen = () => {
      backoff = BACKOFF_MIN_MS;
      state.connected = true;
      state.lastMessageAt = performance.now();
      setConn('up');
      fetchStatus();
      checkHealth();
    };
    sock.onmessage = (ev) => {
      state.lastMessageAt = performance.now();
      state.messages += 1;
      let m;
      try { m = JSON.parse(ev.data); } catch (e) { return; }
      if (!m || typeof m !== 'object') return;
      if (m.type === 'telemetry') onTelemetry(m);
      else if (m.type === 'event') onEvent(m);
    };
    sock.onclose = () => {
      if (ws !== sock) return;
      ws = null;
      state.connected = false;
      setConn('down');
      scheduleReconnect();
    };
    sock.onerror = () => { /* onclose follows */ };
  }

  function scheduleReconnect() {
    if (reconnectTimer) return;
    const delay = Math.min(BACKOFF_MAX_MS, backoff) * (0.75 + Math.random() * 0.5);
    backoff = Math.min(BACKOFF_MAX_MS, backoff * 2);
    state.reconnects += 1;
    reconnectTimer = setTimeout(connect, delay);
  }

  function setConn(s) {
    const el = $('conn');
    el.dataset.state = s;
    el.textContent = s === 'up' ? 'live' : s === 'down' ? 'disconnected — reconnecting' : 'connecting…';
    el.className = 'badge ' + (s === 'up' ? 'badge-up' : s === 'down' ? 'badge-bad' : 'badge-down');
  }

  function onTelemetry(m) {
    if (typeof m.mode === 'string') {
      if (m.mode !== state.mode && (m.mode === 'fault' || state.mode === 'fault')) fetchStatus();
      state.mode = m.mode;
    }
    if (typeof m.step === 'number') {
      state.loopStep = m.step;
      if (state.loopStepAtStatus == null) state.loopStepAtStatus = m.step;
    }
    if (Array.isArray(m.robots)) {
      for (const r of m.robots) {
        const cur = state.robots.get(r.name);
        if (!cur) continue;
        if (typeof r.y === 'number') cur.y = r.y;
        if (Array.isArray(r.joints)) { cur.joints = r.joints; push(state.joints.get(r.name), r.joints.slice(0, 6)); }
        if (typeof r.state === 'string') cur.state = r.state;
        if (typeof r.link === 'boolean') cur.link = r.link;
      }
    }
    // Control-loop latency: the last step's wall time, when the telemetry carries it.
    const us = typeof m.step_us === 'number' ? m.step_us
      : m.latency && typeof m.latency.step_us === 'number' ? m.latency.step_us : null;
    if (us != null) push(state.latency, us);
  }

  function onEvent(m) {
    const name = m.event;
    if (name === 'plate.start') {
      const p = state.plates[m.plate];
      if (p) p.status = 'in_progress';
      state.coopWelder = m.welder || null;
    } else if (name === 'plate.done') {
      const p = state.plates[m.plate];
      if (p) p.status = 'done';
      state.coopWelder = null;
      if (state.job) {
        if (typeof m.plates_done === 'number') state.job.plates_done = m.plates_done;
        if (typeof m.step === 'number') { state.jobStepAtStatus = m.step; state.loopStepAtStatus = state.loopStep; }
      }
      fetchStatus();
    } else if (name === 'fault') {
      state.mode = 'fault';
      state.fault = { code: m.code, message: m.message };
      fetchStatus();
    } else if (name === 'fault.reset') {
      state.fault = null;
      fetchStatus();
    } else if (typeof name === 'string' && (name.startsWith('job.') || name.startsWith('link.'))) {
      if (name === 'job.start') { state.plates = []; state.coopWelder = null; }
      fetchStatus();
    }
  }

  async function checkHealth() {
    const el = $('health');
    try {
      const res = await fetch('healthz', { cache: 'no-store' });
      const text = (await res.text()).trim();
      el.textContent = res.ok ? 'healthy' : `unhealthy: ${text}`;
      el.className = 'badge ' + (res.ok ? 'badge-up' : 'badge-bad');
      el.title = text;
    } catch (e) {
      el.textContent = 'health ?';
      el.className = 'badge';
    }
  }

  // ---------------------------------------------------------------------------------------------
  // The top view.
  const cell = $('cell');
  const ctx = cell.getContext('2d');

  function jobStepNow() {
    if (!state.job) return null;
    if (state.mode === 'running' && state.loopStep != null && state.loopStepAtStatus != null)
      return state.jobStepAtStatus + Math.max(0, state.loopStep - state.loopStepAtStatus);
    return state.jobStepAtStatus;
  }

  function drawCell() {
    const W = cell.width;
    const H = cell.height;
    ctx.clearRect(0, 0, W, H);
    const css = getComputedStyle(document.documentElement);
    const col = (n) => css.getPropertyValue(n).trim();
    const padL = 110;
    const padR = 40;
    const L = state.beamLength || 8;
    const x = (y) => padL + (Math.min(Math.max(y, 0), L) / L) * (W - padL - padR);
    // Rows, top to bottom: left beam, left track (W1, W2), centre track (G), right track (W3, W4), right beam.
    const rows = { beam0: 50, track0: 130, centre: 220, track1: 310, beam1: 390 };

    // Ruler.
    ctx.fillStyle = col('--muted');
    ctx.font = '11px system-ui, sans-serif';
    ctx.textAlign = 'center';
    for (let m = 0; m <= L + 1e-9; m += 1) {
      ctx.fillRect(x(m), H - 14, 1, 5);
      ctx.fillText(`${m} m`, x(m), H - 2);
    }

    // Beams.
    ctx.textAlign = 'right';
    for (const [side, yRow, label] of [[0, rows.beam0, 'left beam'], [1, rows.beam1, 'right beam']]) {
      ctx.fillStyle = col('--beam');
      ctx.fillRect(x(0), yRow - 9, x(L) - x(0), 18);
      ctx.fillStyle = col('--muted');
      ctx.fillText(label, padL - 36, yRow + 4);
      void side;
    }
    // Tracks.
    ctx.strokeStyle = col('--line');
    ctx.lineWidth = 6;
    for (const [yRow, label] of [[rows.track0, 'W1 · W2'], [rows.centre, 'G'], [rows.track1, 'W3 · W4']]) {
      ctx.beginPath();
      ctx.moveTo(x(0), yRow);
      ctx.lineTo(x(L), yRow);
      ctx.stroke();
      ctx.fillStyle = col('--muted');
      ctx.fillText(label, padL - 36, yRow + 4);
    }
    // Plate stack at G's home.
    ctx.fillStyle = col('--pending');
    for (let i = 0; i < 4; i++) ctx.fillRect(x(0) - 26, rows.centre - 26 + i * 4, 18, 3);

    // Plates.
    state.plates.forEach((p, i) => {
      const yRow = p.side === 1 ? rows.beam1 : rows.beam0;
      const c = p.status === 'done' ? col('--done') : p.status === 'in_progress' ? col('--progress') : col('--pending');
      ctx.fillStyle = c;
      ctx.fillRect(x(p.y) - 5, yRow - 16, 10, 32);
      ctx.strokeStyle = '#000';
      ctx.lineWidth = 1;
      ctx.strokeRect(x(p.y) - 5, yRow - 16, 10, 32);
      ctx.fillStyle = col('--text');
      ctx.textAlign = 'center';
      ctx.fillText(String(i), x(p.y), p.side === 1 ? yRow + 30 : yRow - 20);
    });
    if (!state.plates.length && state.plateCountKnown) {
      ctx.fillStyle = col('--muted');
      ctx.textAlign = 'left';
      ctx.fillText(`${state.plateCountKnown} plates (positions not reported by /status)`, x(0), rows.beam0 - 24);
    }

    // Robots.
    const rowOf = { G: rows.centre, W1: rows.track0, W2: rows.track0, W3: rows.track1, W4: rows.track1 };
    const coop = state.coopWelder;
    if (coop) {
      const g = state.robots.get('G');
      const w = state.robots.get(coop);
      if (g && w && g.y != null && w.y != null) {
        ctx.strokeStyle = col('--coop');
        ctx.lineWidth = 3;
        ctx.setLineDash([6, 4]);
        ctx.beginPath();
        ctx.moveTo(x(g.y), rowOf.G);
        ctx.lineTo(x(w.y), rowOf[coop]);
        ctx.stroke();
        ctx.setLineDash([]);
      }
    }
    for (const name of ROBOTS) {
      const r = state.robots.get(name);
      if (!r || r.y == null) continue;
      const cx = x(r.y);
      const cy = rowOf[name];
      const isCoop = name === coop || (name === 'G' && coop);
      if (isCoop) {
        ctx.fillStyle = 'rgba(63, 167, 255, 0.25)';
        ctx.beginPath();
        ctx.arc(cx, cy, 30, 0, Math.PI * 2);
        ctx.fill();
      }
      const stateColor = r.state === 'OPERATIONAL' ? col('--done') : r.state === 'FAULT' ? col('--fault')
        : r.state === 'SAFE' ? col('--progress') : col('--pending');
      ctx.fillStyle = name === 'G' ? '#2d4a6e' : '#3b3f58';
      ctx.strokeStyle = isCoop ? col('--coop') : stateColor;
      ctx.lineWidth = 4;
      ctx.beginPath();
      ctx.roundRect ? ctx.roundRect(cx - 20, cy - 16, 40, 32, 6) : ctx.rect(cx - 20, cy - 16, 40, 32);
      ctx.fill();
      ctx.stroke();
      ctx.fillStyle = '#fff';
      ctx.textAlign = 'center';
      ctx.font = 'bold 13px system-ui, sans-serif';
      ctx.fillText(name, cx, cy + 5);
      ctx.font = '10px system-ui, sans-serif';
      ctx.fillStyle = stateColor;
      ctx.fillText(r.link ? r.state : 'link down', cx, cy + 30);
      ctx.font = '11px system-ui, sans-serif';
    }

    // Stale or disconnected: say so on the view itself.
    const stale = !state.connected || performance.now() - state.lastMessageAt > STALE_MS;
    if (stale) {
      ctx.fillStyle = 'rgba(0,0,0,0.55)';
      ctx.fillRect(0, 0, W, H);
      ctx.fillStyle = '#fff';
      ctx.textAlign = 'center';
      ctx.font = 'bold 18px system-ui, sans-serif';
      ctx.fillText(state.connected ? 'no telemetry' : 'disconnected — reconnecting…', W / 2, H / 2);
      ctx.font = '11px system-ui, sans-serif';
    }
  }

  // ---------------------------------------------------------------------------------------------
  // Plots.
  function drawSeries(canvas, series, colors, opts) {
    const c = canvas.getContext('2d');
    const W = canvas.width;
    const H = canvas.height;
    c.clearRect(0, 0, W, H);
    const n = series.length ? series[0].length : 0;
    let lo = opts.min;
    let hi = opts.max;
    if (lo == null || hi == null) {
      lo = Infinity; hi = -Infinity;
      for (const s of series) for (const v of s) { if (v < lo) lo = v; if (v > hi) hi = v; }
      if (!Number.isFinite(lo)) { lo = 0; hi = 1; }
      if (opts.zero) lo = Math.min(0, lo);
      if (hi - lo < 1e-9) { hi = lo + 1; }
    }
    c.strokeStyle = '#2c3542';
    c.lineWidth = 1;
    for (let i = 1; i < 4; i++) { const yy = (H * i) / 4; c.beginPath(); c.moveTo(0, yy); c.lineTo(W, yy); c.stroke(); }
    series.forEach((s, k) => {
      if (s.length < 2) return;
      c.strokeStyle = colors[k % colors.length];
      c.lineWidth = 1.5;
      c.beginPath();
      s.forEach((v, i) => {
        const px = (i / (HISTORY - 1)) * W + (HISTORY - s.length) * (W / (HISTORY - 1));
        const py = H - ((v - lo) / (hi - lo)) * (H - 4) - 2;
        if (i === 0) c.moveTo(px, py); else c.lineTo(px, py);
      });
      c.stroke();
    });
    c.fillStyle = '#8b97a8';
    c.font = '10px system-ui, sans-serif';
    c.textAlign = 'left';
    c.fillText(opts.label(hi), 4, 11);
    c.fillText(opts.label(lo), 4, H - 3);
    return n;
  }

  const jointCanvases = new Map();
  function buildJointPlots() {
    const host = $('joint-plots');
    for (const name of ROBOTS) {
      const fig = document.createElement('figure');
      const cap = document.createElement('figcaption');
      cap.textContent = name;
      const cv = document.createElement('canvas');
      cv.width = 240;
      cv.height = 90;
      cv.dataset.robot = name;
      fig.append(cap, cv);
      host.append(fig);
      jointCanvases.set(name, cv);
    }
  }

  function drawPlots() {
    const lat = $('latency');
    const n = drawSeries(lat, [state.latency], ['#3fa7ff'], {
      zero: true, label: (v) => `${Math.round(v)} µs`,
    });
    $('latency-note').textContent = n ? `last step ${Math.round(state.latency[state.latency.length - 1])} µs`
      : 'waiting for the stream\'s step_us';
    for (const [name, cv] of jointCanvases) {
      const hist = state.joints.get(name);
      const series = [0, 1, 2, 3, 4, 5].map((j) => hist.map((s) => (typeof s[j] === 'number' ? s[j] : 0)));
      drawSeries(cv, series, JOINT_COLORS, { min: -Math.PI, max: Math.PI, label: (v) => v.toFixed(2) });
    }
  }

  // ---------------------------------------------------------------------------------------------
  // The side panel.
  function renderPanel() {
    const mode = $('mode');
    mode.textContent = `mode ${state.mode}`;
    mode.className = 'badge ' + (state.mode === 'fault' ? 'badge-bad' : state.mode === 'running' ? 'badge-up' : '');
    $('controller').textContent = state.controller
      ? `controller ${state.controller}` + (state.controllerFallback ? ` (fallback: ${state.controllerFallback})` : '')
      : '';

    const banner = $('fault');
    const faulted = state.mode === 'fault' || !!state.fault;
    banner.hidden = !faulted;
    if (faulted) {
      const f = state.fault || {};
      $('fault-text').textContent = `${f.code || 'fault'}: ${f.message || 'all motion stopped'} — all motion stopped; reset from the control station`;
    }
    document.body.classList.toggle('faulted', faulted);

    const j = state.job;
    $('job').hidden = !j;
    $('job-none').hidden = !!j;
    if (j) {
      const total = j.plates_total || state.plates.length || 0;
      const done = j.plates_done || 0;
      $('job-id').textContent = String(j.id);
      $('job-plates').textContent = `${done} done · ${j.plates_in_progress || 0} in progress · ${j.plates_pending ?? '–'} pending / ${total}`;
      $('job-bar').style.width = total ? `${(100 * done) / total}%` : '0';
      $('job-phase').textContent = j.gripper_phase || '–';
      const step = jobStepNow();
      const dt = state.dt;
      const remain = Math.max(0, (j.eta_makespan_steps || 0) - (step || 0));
      $('job-eta').textContent = j.eta_makespan_steps
        ? `${fmtSeconds((remain * dt) / (state.timeScale || 1))} wall (cell ${fmt(remain * dt)} s)` : '–';
      $('job-makespan').textContent = step != null ? `${step} steps (${fmt(step * dt)} s)` : '–';
      $('job-lb').textContent = j.lb_steps ? `${j.lb_steps} steps (${fmt(j.lb_steps * dt)} s)` : '–';
      $('job-pred').textContent = j.predicted_steps ? `${j.predicted_steps} steps` : '–';
      const scale = Math.max(j.lb_steps || 1, j.eta_makespan_steps || 0, step || 0) * 1.1;
      $('lb-bar').style.width = `${(100 * (step || 0)) / scale}%`;
      $('lb-mark').style.left = `${(100 * (j.lb_steps || 0)) / scale}%`;
    }
    const lj = state.lastJob;
    $('last-job').textContent = lj
      ? `last job ${lj.id}: ${lj.status}, makespan ${lj.makespan_steps} steps vs LB ${lj.lb_steps} (+${fmt(100 * (lj.makespan_steps / Math.max(1, lj.lb_steps) - 1))}%)`
      : '';

    const tbody = document.querySelector('#robots tbody');
    if (!tbody.children.length) {
      for (const name of ROBOTS) {
        const tr = document.createElement('tr');
        tr.dataset.robot = name;
        for (let i = 0; i < 4; i++) tr.append(document.createElement('td'));
        tbody.append(tr);
      }
    }
    for (const tr of tbody.children) {
      const name = tr.dataset.robot;
      const r = state.robots.get(name);
      const td = tr.children;
      td[0].textContent = name;
      td[1].textContent = fmt(r.y, 2);
      td[2].textContent = r.state;
      td[2].className = `state-${r.state}`;
      td[3].textContent = r.link ? 'up' : 'down';
      tr.classList.toggle('coop', name === state.coopWelder || (name === 'G' && !!state.coopWelder));
      tr.dataset.y = r.y == null ? '' : String(r.y);
    }
    $('stats').textContent = `${state.messages} messages · ${state.reconnects} reconnects${state.statusNote ? ' · ' + state.statusNote : ''}`;
    // For tests and curious operators: the page's view of the cell.
    document.body.dataset.platesDone = String(state.plates.filter((p) => p.status === 'done').length);
    document.body.dataset.mode = state.mode;
    document.body.dataset.connected = String(state.connected);
  }

  function frame() {
    drawCell();
    drawPlots();
    renderPanel();
    requestAnimationFrame(frame);
  }

  buildJointPlots();
  renderPanel();
  connect();
  setInterval(checkHealth, HEALTH_EVERY_MS);
  requestAnimationFrame(frame);
  window.hbeamTwin = state;  // read-only introspection (e2e test)
})();
