// kspace's page: draw a scene on the camera frame, plan, servo, watch.
// Plain JavaScript, no build step; talks to the JSON API and listens to
// the server's events (see crates/kspace-ui/src/http.rs).
'use strict';

const $ = (id) => document.getElementById(id);
const view = $('view');
const ctx = view.getContext('2d');

// The session token the server printed in the page's address (?token=):
// every API request carries it, and the server refuses those without it.
const TOKEN = new URLSearchParams(window.location.search).get('token') || '';

// `url` with the token as a query parameter (for the event stream, frames
// and downloads, which cannot carry a header).
function withToken(url) {
  return url + (url.includes('?') ? '&' : '?') + 'token=' + encodeURIComponent(TOKEN);
}

// Everything the page knows; tests read it too (window.kspace).
const K = (window.kspace = {
  client: null,        // this page's secret id, from its hello event
  seat: null,          // this page's seat, what other pages know it by
  controller: null,    // the controlling page's seat
  info: null,
  scene: null,
  sceneDirty: false,
  state: null,
  live: null,          // keypoints of the latest step during a run
  trail: [],           // tool-tip positions of the run so far
  errorSeries: [],     // [t, error px]
  qdotSeries: [],      // [t, [qdot...]]
  waypoint: null,
  selected: -1,
  draft: null,         // the shape being drawn
  drawn: { frames: 0, pathSegments: 0 },
  connected: false,
  lost: false,         // the event stream broke: the server is gone
});

// The frame on show, and the next one loading (swapped in once loaded,
// so a frame in flight never blanks the view).
let frame = new Image();
let frameBusy = false;
let frameWanted = false;

// ----- talking to the server -----

async function api(method, url, body) {
  const opts = { method, headers: { 'x-kspace-token': TOKEN } };
  if (K.client !== null) opts.headers['x-client'] = String(K.client);
  if (method !== 'GET') {
    // The server takes JSON bodies only.
    opts.body = body === undefined ? '{}' : typeof body === 'string' ? body : JSON.stringify(body);
    opts.headers['content-type'] = 'application/json';
  }
  let r;
  try {
    r = await fetch(url, opts);
  } catch (e) {
    throw new Error('the server cannot be reached: ' + e.message);
  }
  const text = await r.text();
  let v = null;
  try { v = text ? JSON.parse(text) : null; } catch (_) { v = null; }
  if (!r.ok) throw new Error(v && v.error ? v.error : `${r.status} ${r.statusText}`);
  return v;
}

function say(text, kind) {
  // Once the connection is lost, that notice stays: a reply that was
  // already on its way (a run's "Running") must not hide it.
  if (K.lost) return;
  const m = $('message');
  m.textContent = text;
  m.className = kind || 'info';
}

async function attempt(what, f) {
  try {
    await f();
  } catch (e) {
    say(`${what}: ${e.message}`, 'error');
  }
}

function isController() {
  return K.seat !== null && K.controller === K.seat;
}

function updateRole() {
  const role = $('role');
  if (!K.connected) {
    role.textContent = 'not connected';
  } else if (isController()) {
    role.textContent = 'this page controls the robot';
  } else if (K.controller === null) {
    role.textContent = 'no page controls the robot';
  } else {
    role.textContent = 'watching (another page controls the robot)';
  }
  $('take-control').hidden = !(K.connected && K.controller === null);
  const running = K.state && K.state.running;
  for (const id of ['plan', 'place', 'save-scene', 'propose', 'load-scene']) {
    $(id).disabled = !isController() || running;
  }
  $('run').disabled = !isController() || running;
}

// ----- events -----

function connect() {
  const es = new EventSource(withToken('/api/events'));
  es.onmessage = (m) => {
    let e;
    try { e = JSON.parse(m.data); } catch (_) { return; }
    handle(e);
  };
  es.onerror = () => {
    es.close();
    K.connected = false;
    $('connection').textContent = 'connection lost';
    $('connection').className = 'lost';
    say('Lost the connection to the server. A run in progress has stopped (the server stops the robot when the controlling page goes away). Reload the page once the server is back.', 'error');
    K.lost = true;
    updateRole();
  };
}

function handle(e) {
  switch (e.type) {
    case 'hello':
      K.client = e.client;
      K.seat = e.seat;
      K.controller = e.controller;
      K.connected = true;
      $('connection').textContent = 'connected';
      $('connection').className = '';
      updateRole();
      break;
    case 'status':
      K.controller = e.controller;
      if (K.state) K.state.running = e.running;
      if (e.message && e.message.startsWith('the controlling page went away')) say(e.message, 'error');
      updateRole();
      break;
    case 'run_start':
      K.errorSeries = [];
      K.qdotSeries = [];
      K.trail = [];
      K.waypoint = null;
      if (K.state) K.state.running = true;
      $('run-info').textContent = `running: 0 / ${e.waypoints} waypoints`;
      $('robot-info').textContent = `${K.info.robot}: moving`;
      updateRole();
      break;
    case 'step':
      K.live = e.keypoints;
      if (e.keypoints.length) K.trail.push(e.keypoints[e.keypoints.length - 1]);
      if (e.error_px !== null) K.errorSeries.push([e.t, e.error_px]);
      K.qdotSeries.push([e.t, e.qdot]);
      K.waypoint = e.waypoint;
      $('run-info').textContent = e.waypoint === null
        ? `running: t = ${e.t.toFixed(1)} s${clock()}, estimating the Jacobian from small test motions`
        : `running: t = ${e.t.toFixed(1)} s${clock()}, waypoint ${e.waypoint} of ${e.n_waypoints}, error ${e.error_px === null ? '-' : e.error_px.toFixed(1)} px`;
      wantFrame();
      plots();
      redraw();
      break;
    case 'run_end': {
      const s = e.summary;
      K.live = null;
      const how = s.success ? 'reached the goal' : `stopped: ${s.failure || 'goal not reached'}`;
      const rest = s.at_rest ? 'the arm is at rest' : 'the arm is NOT at rest';
      $('run-info').textContent = `run ended: ${how}; ${rest}` +
        (s.waypoints !== undefined ? ` (${s.waypoints_reached}/${s.waypoints} waypoints, final error ${s.final_error_px === null ? '-' : s.final_error_px.toFixed(1)} px)` : '');
      say(`Run ended: ${how}; ${rest}.`, s.success ? 'info' : 'error');
      refreshState().then(robot);
      wantFrame();
      break;
    }
    case 'scene':
      if (!isController() || !K.sceneDirty) loadScene();
      break;
    case 'goal':
    case 'plan':
    case 'moved':
      refreshState();
      if (e.type === 'moved' || !K.info.simulated) wantFrame();
      break;
    default:
      break;
  }
}

// ----- state from the server -----

async function refreshState() {
  K.state = await api('GET', '/api/state');
  K.controller = K.state.controller;
  const g = K.state.goal;
  $('goal-info').textContent = g ? `Goal: node ${g.node}.` : 'Goal: click near a grey dot (a recorded tool-tip position).';
  const p = K.state.plan;
  if (p) {
    const stale = K.state.plan_is_current ? '' : ' (the arm moved since: plan again)';
    $('plan-info').textContent = `path of ${p.waypoints.length} waypoints on ${K.info.roadmaps[p.roadmap].name} in ${p.planning_ms.toFixed(1)} ms: ${p.edges_checked} edges checked, ${p.edges_invalidated} invalidated, ${p.searches} searches${stale}`;
  } else {
    $('plan-info').textContent = '';
  }
  updateRole();
  redraw();
}

async function loadScene() {
  K.scene = await api('GET', '/api/scene');
  K.sceneDirty = false;
  $('margin').value = K.scene.safety_margin_px;
  $('scene-status').textContent = '';
  K.selected = -1;
  obstacleTable();
  redraw();
}

async function robot() {
  const r = await api('GET', '/api/robot');
  const peak = r.qdot_rad_s.reduce((m, v) => Math.max(m, Math.abs(v)), 0);
  const source = r.ground_truth ? 'simulator ground truth' : 'last command';
  $('robot-info').textContent = `${r.robot}: ${r.running ? 'moving' : (r.at_rest ? 'at rest' : 'coming to rest')}, largest |qdot| ${peak.toFixed(4)} rad/s (${source})`;
  return r;
}

// The run's clock, as the page names it.
function clock() {
  if (K.info.simulated) return ' (simulated)';
  return K.info.rehearsal ? ' (rehearsal, nothing moves)' : '';
}

function wantFrame() {
  frameWanted = true;
  if (!frameBusy) nextFrame();
}

function nextFrame() {
  if (!frameWanted) return;
  frameWanted = false;
  frameBusy = true;
  const next = new Image();
  next.onload = () => {
    frame = next;
    frameBusy = false;
    K.drawn.frames += 1;
    redraw();
    setTimeout(nextFrame, 120);
  };
  next.onerror = () => {
    frameBusy = false;
  };
  next.src = withToken(`/api/frame.jpg?n=${Date.now()}`);
}

// ----- the scene, locally, until applied -----

function sceneChanged() {
  K.sceneDirty = true;
  $('scene-status').textContent = 'unsaved changes';
  obstacleTable();
  redraw();
}

function obstacleTable() {
  const body = document.querySelector('#obstacles tbody');
  body.textContent = '';
  if (!K.scene) return;
  K.scene.obstacles.forEach((o, i) => {
    const tr = document.createElement('tr');
    if (i === K.selected) tr.className = 'selected';
    const cell = (node) => { const td = document.createElement('td'); td.append(node); tr.append(td); return td; };
    cell(String(i + 1));
    cell(o.type);
    const name = document.createElement('input');
    name.value = o.name || '';
    name.onchange = () => { if (name.value) o.name = name.value; else delete o.name; sceneChanged(); };
    cell(name);
    const margin = document.createElement('input');
    margin.type = 'number'; margin.min = '0'; margin.step = '1';
    margin.placeholder = String(K.scene.safety_margin_px);
    if (o.margin_px !== undefined) margin.value = o.margin_px;
    margin.onchange = () => {
      const v = parseFloat(margin.value);
      if (margin.value === '' || !(v >= 0)) delete o.margin_px; else o.margin_px = v;
      sceneChanged();
    };
    cell(margin);
    if (o.type === 'rectangle') {
      const angle = document.createElement('input');
      angle.type = 'number'; angle.step = '1'; angle.value = o.angle_deg || 0;
      angle.onchange = () => { o.angle_deg = parseFloat(angle.value) || 0; sceneChanged(); };
      cell(angle);
    } else {
      cell('');
    }
    const del = document.createElement('button');
    del.textContent = 'delete';
    del.onclick = () => { K.scene.obstacles.splice(i, 1); K.selected = -1; sceneChanged(); };
    cell(del);
    tr.onclick = (ev) => { if (ev.target.tagName !== 'INPUT' && ev.target.tagName !== 'BUTTON') { K.selected = i; obstacleTable(); redraw(); } };
    body.append(tr);
  });
}

async function applyScene() {
  K.scene.safety_margin_px = Math.max(0, parseFloat($('margin').value) || 0);
  const r = await api('PUT', '/api/scene', JSON.stringify(K.scene));
  K.sceneDirty = false;
  $('scene-status').textContent = r.saved_to ? `saved to ${r.saved_to}` : 'applied (the server was started without --scene: download it to keep it)';
  return r;
}

// ----- shapes -----

function outline(o) {
  switch (o.type) {
    case 'rectangle': {
      const [cx, cy] = o.center, [w, h] = o.size, a = (o.angle_deg || 0) * Math.PI / 180;
      const c = Math.cos(a), s = Math.sin(a);
      return [[-w / 2, -h / 2], [w / 2, -h / 2], [w / 2, h / 2], [-w / 2, h / 2]]
        .map(([x, y]) => [cx + c * x - s * y, cy + s * x + c * y]);
    }
    case 'triangle':
    case 'polygon':
      return o.points;
    default:
      return null;
  }
}

function shapePath(o) {
  const p = new Path2D();
  if (o.type === 'circle') {
    p.arc(o.center[0], o.center[1], o.radius, 0, 2 * Math.PI);
  } else {
    const pts = outline(o);
    pts.forEach(([x, y], i) => (i ? p.lineTo(x, y) : p.moveTo(x, y)));
    p.closePath();
  }
  return p;
}

function moveShape(o, dx, dy) {
  if (o.center) o.center = [o.center[0] + dx, o.center[1] + dy];
  if (o.points) o.points = o.points.map(([x, y]) => [x + dx, y + dy]);
}

function round1(v) { return Math.round(v * 10) / 10; }

function draftShape(tool, a, b) {
  const [dx, dy] = [b[0] - a[0], b[1] - a[1]];
  switch (tool) {
    case 'rectangle':
      return { type: 'rectangle', center: [round1((a[0] + b[0]) / 2), round1((a[1] + b[1]) / 2)], size: [round1(Math.abs(dx)), round1(Math.abs(dy))], angle_deg: 0 };
    case 'rotated': {
      const len = Math.hypot(dx, dy);
      return { type: 'rectangle', center: [round1((a[0] + b[0]) / 2), round1((a[1] + b[1]) / 2)], size: [round1(len), 30], angle_deg: round1(Math.atan2(dy, dx) * 180 / Math.PI) };
    }
    case 'circle':
      return { type: 'circle', center: [round1(a[0]), round1(a[1])], radius: round1(Math.hypot(dx, dy)) };
    default:
      return null;
  }
}

function bigEnough(o) {
  if (o.type === 'circle') return o.radius >= 2;
  if (o.type === 'rectangle') return o.size[0] >= 2 && o.size[1] >= 2;
  return true;
}

// ----- the canvas -----

function tool() {
  return document.querySelector('input[name=tool]:checked').value;
}

function at(ev) {
  const r = view.getBoundingClientRect();
  return [(ev.clientX - r.left) * view.width / r.width, (ev.clientY - r.top) * view.height / r.height];
}

let drag = null;

view.addEventListener('mousedown', (ev) => {
  if (!K.scene) return;
  const p = at(ev);
  const t = tool();
  if (t === 'select') {
    for (let i = K.scene.obstacles.length - 1; i >= 0; i--) {
      if (ctx.isPointInPath(shapePath(K.scene.obstacles[i]), p[0], p[1])) {
        K.selected = i;
        drag = { kind: 'move', last: p };
        obstacleTable();
        redraw();
        return;
      }
    }
    K.selected = -1;
    obstacleTable();
    redraw();
  } else if (t === 'rectangle' || t === 'rotated' || t === 'circle') {
    drag = { kind: 'draw', tool: t, from: p };
  }
});

view.addEventListener('mousemove', (ev) => {
  if (!drag) return;
  const p = at(ev);
  if (drag.kind === 'move') {
    moveShape(K.scene.obstacles[K.selected], p[0] - drag.last[0], p[1] - drag.last[1]);
    drag.last = p;
    drag.moved = true;
    redraw();
  } else {
    K.draft = draftShape(drag.tool, drag.from, p);
    redraw();
  }
});

view.addEventListener('mouseup', (ev) => {
  if (!drag) return;
  const p = at(ev);
  if (drag.kind === 'draw') {
    const o = draftShape(drag.tool, drag.from, p);
    K.draft = null;
    if (o && bigEnough(o)) {
      K.scene.obstacles.push(o);
      K.selected = K.scene.obstacles.length - 1;
      sceneChanged();
    } else {
      redraw();
    }
  } else if (drag.moved) {
    sceneChanged();
  }
  drag = null;
});

let clicks = [];

view.addEventListener('click', (ev) => {
  const p = at(ev).map(round1);
  const t = tool();
  if (t === 'goal') {
    attempt('Goal', async () => {
      const g = await api('POST', '/api/goal', { x: p[0], y: p[1] });
      say(`Goal: node ${g.node}.`, 'info');
      await refreshState();
    });
  } else if (t === 'triangle' || t === 'polygon') {
    clicks.push(p);
    if (t === 'triangle' && clicks.length === 3) {
      K.scene.obstacles.push({ type: 'triangle', points: clicks });
      clicks = [];
      K.selected = K.scene.obstacles.length - 1;
      sceneChanged();
    }
    K.draft = clicks.length ? { type: 'open', points: clicks } : null;
    $('finish-polygon').hidden = !(t === 'polygon' && clicks.length >= 3);
    redraw();
  }
});

function finishPolygon() {
  if (clicks.length >= 3) {
    K.scene.obstacles.push({ type: 'polygon', points: clicks });
    K.selected = K.scene.obstacles.length - 1;
    sceneChanged();
  }
  clicks = [];
  K.draft = null;
  $('finish-polygon').hidden = true;
  redraw();
}

view.addEventListener('dblclick', () => { if (tool() === 'polygon') finishPolygon(); });
view.addEventListener('keydown', (ev) => {
  if (ev.key === 'Enter' && tool() === 'polygon') finishPolygon();
  if (ev.key === 'Escape') { clicks = []; K.draft = null; $('finish-polygon').hidden = true; redraw(); }
  if ((ev.key === 'Delete' || ev.key === 'Backspace') && K.selected >= 0) {
    K.scene.obstacles.splice(K.selected, 1);
    K.selected = -1;
    sceneChanged();
  }
});

const HINTS = {
  goal: 'Click near a grey dot to pick the goal (the dataset state whose tool tip is nearest).',
  select: 'Drag an obstacle to move it; Delete removes the selected one.',
  rectangle: 'Drag a rectangle corner to corner.',
  rotated: 'Drag along one side (its direction sets the angle); the other side is 30 px, edit the size in the scene file or the angle below.',
  circle: 'Drag from the centre out to the radius.',
  triangle: 'Click three corners.',
  polygon: 'Click the corners; double-click, Enter or "Finish polygon" closes it. Escape drops it.',
};

for (const r of document.querySelectorAll('input[name=tool]')) {
  r.addEventListener('change', () => {
    clicks = [];
    K.draft = null;
    $('finish-polygon').hidden = true;
    $('hint').textContent = HINTS[tool()];
    redraw();
  });
}

function chain(points, colour, width) {
  if (!points || points.length < 2) return;
  ctx.strokeStyle = colour;
  ctx.lineWidth = width;
  ctx.beginPath();
  points.forEach(([x, y], i) => (i ? ctx.lineTo(x, y) : ctx.moveTo(x, y)));
  ctx.stroke();
  ctx.fillStyle = colour;
  for (const [x, y] of points) {
    ctx.beginPath();
    ctx.arc(x, y, width + 1, 0, 2 * Math.PI);
    ctx.fill();
  }
}

// The tool-tip path's colour (tests look for it on the canvas).
const PATH_COLOUR = 'rgb(0, 229, 255)';

function redraw() {
  ctx.setTransform(1, 0, 0, 1, 0, 0);
  ctx.clearRect(0, 0, view.width, view.height);
  if (frame.complete && frame.naturalWidth) ctx.drawImage(frame, 0, 0, view.width, view.height);
  // The dataset's coverage: every recorded tool tip.
  if (K.info) {
    ctx.fillStyle = 'rgba(200, 200, 200, 0.55)';
    for (const [x, y] of K.info.coverage) ctx.fillRect(x - 1, y - 1, 2, 2);
  }
  // Obstacles, each with its margin (a round offset: a wide round stroke).
  if (K.scene) {
    const m0 = parseFloat($('margin').value) || 0;
    K.scene.obstacles.forEach((o, i) => {
      const p = shapePath(o);
      const m = o.margin_px !== undefined ? o.margin_px : m0;
      if (m > 0) {
        ctx.lineJoin = 'round';
        ctx.lineWidth = 2 * m;
        ctx.strokeStyle = 'rgba(255, 152, 0, 0.25)';
        ctx.stroke(p);
      }
      ctx.fillStyle = i === K.selected ? 'rgba(255, 87, 34, 0.6)' : 'rgba(229, 57, 53, 0.45)';
      ctx.fill(p);
      ctx.lineWidth = i === K.selected ? 2 : 1;
      ctx.strokeStyle = 'rgb(183, 28, 28)';
      ctx.stroke(p);
    });
  }
  if (K.draft) {
    ctx.setLineDash([6, 4]);
    ctx.strokeStyle = '#ffeb3b';
    ctx.lineWidth = 2;
    if (K.draft.type === 'open') {
      ctx.beginPath();
      K.draft.points.forEach(([x, y], i) => (i ? ctx.lineTo(x, y) : ctx.moveTo(x, y)));
      ctx.stroke();
    } else {
      ctx.stroke(shapePath(K.draft));
    }
    ctx.setLineDash([]);
  }
  const st = K.state;
  // The edges the lazy search checked: green free, red in collision.
  if (st && st.plan) {
    ctx.lineWidth = 1;
    for (const [x0, y0, x1, y1, hit] of st.plan.checked) {
      ctx.strokeStyle = hit ? 'rgba(244, 67, 54, 0.8)' : 'rgba(76, 175, 80, 0.5)';
      ctx.beginPath();
      ctx.moveTo(x0, y0);
      ctx.lineTo(x1, y1);
      ctx.stroke();
    }
    for (const w of st.plan.waypoints) chain(w, 'rgba(0, 229, 255, 0.18)', 1);
    const tips = st.plan.waypoints.map((w) => w[w.length - 1]);
    ctx.strokeStyle = PATH_COLOUR;
    ctx.lineWidth = 3;
    ctx.beginPath();
    tips.forEach(([x, y], i) => (i ? ctx.lineTo(x, y) : ctx.moveTo(x, y)));
    ctx.stroke();
    K.drawn.pathSegments = Math.max(0, tips.length - 1);
  } else {
    K.drawn.pathSegments = 0;
  }
  if (st && st.goal) chain(st.goal.keypoints, 'rgb(255, 235, 59)', 2);
  if (K.trail.length > 1) {
    ctx.strokeStyle = 'rgb(255, 255, 255)';
    ctx.lineWidth = 2;
    ctx.beginPath();
    K.trail.forEach(([x, y], i) => (i ? ctx.lineTo(x, y) : ctx.moveTo(x, y)));
    ctx.stroke();
  }
  const now = K.live || (st && st.observed);
  if (now) chain(now, 'rgb(255, 112, 67)', 2);
}

// ----- plots -----

function plot(canvas, series, colours) {
  const c = canvas.getContext('2d');
  const w = canvas.width, h = canvas.height, pad = 28;
  c.clearRect(0, 0, w, h);
  c.fillStyle = '#fff';
  c.fillRect(0, 0, w, h);
  if (!series.length || !series[0].length) return;
  let t1 = 0, lo = Infinity, hi = -Infinity;
  for (const s of series) for (const [t, v] of s) { t1 = Math.max(t1, t); lo = Math.min(lo, v); hi = Math.max(hi, v); }
  if (lo === hi) { lo -= 1; hi += 1; }
  if (lo > 0) lo = 0;
  t1 = Math.max(t1, 1);
  const X = (t) => pad + (w - pad - 6) * t / t1;
  const Y = (v) => h - pad + (pad + 6 - h) * (v - lo) / (hi - lo);
  c.strokeStyle = '#999';
  c.lineWidth = 1;
  c.beginPath(); c.moveTo(pad, 4); c.lineTo(pad, h - pad); c.lineTo(w - 4, h - pad); c.stroke();
  c.fillStyle = '#555';
  c.font = '10px sans-serif';
  c.fillText(hi.toPrecision(3), 2, 12);
  c.fillText(lo.toPrecision(3), 2, h - pad);
  c.fillText(`${t1.toFixed(1)} s`, w - 40, h - 8);
  if (lo < 0 && hi > 0) { c.strokeStyle = '#ddd'; c.beginPath(); c.moveTo(pad, Y(0)); c.lineTo(w - 4, Y(0)); c.stroke(); }
  series.forEach((s, k) => {
    c.strokeStyle = colours[k % colours.length];
    c.lineWidth = 1.5;
    c.beginPath();
    s.forEach(([t, v], i) => (i ? c.lineTo(X(t), Y(v)) : c.moveTo(X(t), Y(v))));
    c.stroke();
  });
}

function plots() {
  plot($('plot-error'), [K.errorSeries], ['#1565c0']);
  const n = K.qdotSeries.length ? K.qdotSeries[0][1].length : 0;
  const per = [];
  for (let j = 0; j < n; j++) per.push(K.qdotSeries.map(([t, q]) => [t, q[j]]));
  plot($('plot-qdot'), per, ['#d32f2f', '#388e3c', '#7b1fa2']);
}

// ----- buttons -----

$('take-control').onclick = () => attempt('Take control', async () => {
  await api('POST', '/api/control');
  say('This page controls the robot.', 'info');
});

$('save-scene').onclick = () => attempt('Scene', async () => {
  const r = await applyScene();
  say(`Scene applied: ${r.obstacles} obstacles${r.saved_to ? `, saved to ${r.saved_to}` : ''}.`, 'info');
  await refreshState();
});

$('load-scene').onchange = (ev) => attempt('Scene', async () => {
  const f = ev.target.files[0];
  if (!f) return;
  const text = await f.text();
  ev.target.value = '';
  const r = await api('PUT', '/api/scene', text);
  await loadScene();
  say(`Loaded ${f.name}: ${r.obstacles} obstacles${r.saved_to ? `, saved to ${r.saved_to}` : ''}.`, 'info');
});

$('download-scene').onclick = () => {
  K.scene.safety_margin_px = Math.max(0, parseFloat($('margin').value) || 0);
  const blob = new Blob([JSON.stringify(K.scene, null, 2)], { type: 'application/json' });
  const a = document.createElement('a');
  a.href = URL.createObjectURL(blob);
  a.download = 'scene.json';
  a.click();
  URL.revokeObjectURL(a.href);
};

$('propose').onclick = () => attempt('Propose obstacles', async () => {
  const r = await api('POST', '/api/scene/detect');
  for (const o of r.obstacles) K.scene.obstacles.push(o);
  sceneChanged();
  say(`Proposed ${r.obstacles.length} obstacles from the frame: edit or delete them, then apply.`, 'info');
});

$('margin').onchange = () => sceneChanged();
$('finish-polygon').onclick = finishPolygon;

$('plan').onclick = () => attempt('Plan', async () => {
  if (K.sceneDirty) await applyScene();
  say('Planning…', 'info');
  const p = await api('POST', '/api/plan', { roadmap: parseInt($('roadmap').value, 10) || 0 });
  await refreshState();
  say(`Planned ${p.waypoints.length} waypoints in ${p.planning_ms.toFixed(1)} ms.`, 'info');
});

$('place').onclick = () => attempt('Place', async () => {
  await api('POST', '/api/place', { node: parseInt($('place-node').value, 10) });
  await refreshState();
  say('The simulated arm was placed there.', 'info');
});

$('run').onclick = () => attempt('Run', async () => {
  // A real robot moves only once the user has confirmed it.
  if (K.info.confirm && !window.confirm(K.info.confirm)) {
    say('Not run: the run was not confirmed.', 'info');
    return;
  }
  // The confirmation is this page's, for this plan, and moves the arm once.
  const body = {};
  if (K.info.confirm) body.confirm = (await api('POST', '/api/run/confirm')).confirmation;
  await api('POST', '/api/run', body);
  say('Running: STOP zeroes the arm at once.', 'info');
});

$('stop').onclick = () => attempt('Stop', async () => {
  const r = await api('POST', '/api/stop');
  if (!r.stopping) say(r.message, 'info');
});

$('dl-picture').onclick = () => {
  const a = document.createElement('a');
  a.href = view.toDataURL('image/png');
  a.download = 'kspace-view.png';
  a.click();
};

// ----- start -----

attempt('Start', async () => {
  $('dl-log').href = withToken('/api/run/log.csv');
  $('dl-json').href = withToken('/api/run/result.json');
  if (!TOKEN) {
    say('This address has no session token: open the one the server printed (it ends in ?token=...).', 'error');
  }
  K.info = await api('GET', '/api/info');
  view.width = K.info.image_size[0];
  view.height = K.info.image_size[1];
  const sel = $('roadmap');
  K.info.roadmaps.forEach((r, i) => {
    const o = document.createElement('option');
    o.value = String(i);
    o.textContent = r.name;
    sel.append(o);
  });
  $('hint').textContent = HINTS[tool()];
  $('devices').textContent = `Robot: ${K.info.robot}. Camera: ${K.info.camera}.`;
  $('place-row').hidden = !K.info.simulated;
  $('propose').hidden = !K.info.simulated;
  await loadScene();
  await refreshState();
  await robot();
  plots();
  connect();
  wantFrame();
  if (K.info.live) setInterval(watchLive, 250);
});

// A live camera between runs: its latest frame and keypoints.
async function watchLive() {
  if (K.state && K.state.running) return;
  wantFrame();
  try {
    const o = await api('GET', '/api/observed');
    if (o.camera_error) say(`The camera: ${o.camera_error}`, 'error');
    if (K.state) {
      K.state.observed = o.observed;
      K.state.lost_sight = o.lost_sight;
    }
    redraw();
  } catch (_) { /* the next tick tries again */ }
}
