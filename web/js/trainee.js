// Trainee view: the C-arm monitor. Live mode draws the tool continuously;
// realistic mode holds the last image and takes a new one while the pedal
// (space bar, foot switch sending a key, or the SHOT button) is pressed.

import { LiveSocket, cameraIsStale, describeNotVisible } from './live.js';
import { FluoroView } from './fluoro.js';
import { loadViews } from './api.js';
import { angleReadout, orientationLetters, loadTools, toolFor, toolNames } from './geometry.js';
import { $, el, installShortcutHelp, isTyping, fmtNumber } from './ui.js';

const NOT_SEEN_AFTER_MS = 500;   // no pose this long = tool not seen
const PULSE_S = 0.2;             // one shot = one pulse (as the server's session metrics count it)

const params = new URLSearchParams(location.search);
const state = {
  views: [],
  index: 0,
  mode: params.get('mode') === 'realistic' ? 'realistic' : 'live',
  modeFromSession: false,
  shots: 0,
  exposureS: 0,
  exposingSince: 0,      // performance.now() while the pedal is down, else 0
  heldPose: null,        // realistic mode: the tool as the last shot saw it
  heldPoses: [],         // ... and every tool the shot saw (spec section 6: one pose per tool)
  heldView: null,        // realistic mode: view id of the held image (null: none yet)
  session: null,
  lastTick: performance.now(),
};

const canvas = $('#fluoro');
const fluoro = new FluoroView(canvas);
const live = new LiveSocket();
window.station = { live, fluoro, state };   // for tests and the console

// ---- views ----

function renderViewButtons() {
  const nav = $('#views');
  nav.replaceChildren(
    ...state.views.map((v, i) => el('button', {
      class: 'view-button', 'data-view': v.id, title: `${v.label || v.id} (key ${i + 1})`,
      onclick: () => selectView(i),
    }, el('span', { class: 'key' }, String(i + 1)), el('span', { class: 'label' }, v.label || v.id))));
  if (!state.views.length) {
    nav.append(el('div', { class: 'muted small' }, 'No C-arm views: the server has no CT loaded.'));
  }
}

function selectView(i, { send = true } = {}) {
  if (!state.views.length) return;
  i = Math.max(0, Math.min(state.views.length - 1, i));
  const changed = i !== state.index || !fluoro.view;
  state.index = i;
  const view = state.views[i];
  for (const b of document.querySelectorAll('.view-button')) b.classList.toggle('active', b.dataset.view === view.id);
  document.body.dataset.view = view.id;
  history.replaceState(null, '', `${location.pathname}${location.search}#view=${encodeURIComponent(view.id)}`);
  $('#angles').textContent = angleReadout(view.angles);
  $('#view-name').textContent = view.label || view.id;
  const letters = orientationLetters(view.angles);
  for (const side of ['left', 'right', 'top', 'bottom']) $(`#ori-${side}`).textContent = letters[side];
  if (changed) {
    fluoro.setView(view);
    if (send) {
      live.send({ type: 'view', id: view.id });
      // Live mode: each view change is one fluoro shot (spec section 2).
      if (state.mode === 'live') addShot(0);
    }
  }
  applyMode();
}

// ---- modes, shots, exposure ----

function addShot(exposureS = 0) {
  state.shots += 1;
  state.exposureS += exposureS;
  renderCounters();
}

function renderCounters() {
  const s = $('#shots');
  s.textContent = String(state.shots);
  s.dataset.count = String(state.shots);
  $('#exposure').textContent = `${fmtNumber(currentExposure(), 1)} s`;
}

function currentExposure() {
  return state.exposureS;
}

function setMode(mode, fromSession = false) {
  state.mode = mode === 'realistic' ? 'realistic' : 'live';
  state.modeFromSession = fromSession;
  state.heldPose = null;
  state.heldPoses = [];
  state.heldView = null;
  applyMode();
}

function applyMode() {
  if (!state.views.length && document.body.dataset.ready === 'true') return;
  const realistic = state.mode === 'realistic';
  document.body.dataset.mode = state.mode;
  $('#mode').textContent = realistic ? 'LAST IMAGE HOLD' : 'LIVE';
  $('#mode').classList.toggle('accent', !realistic);
  $('#shot-button').classList.toggle('hidden', !realistic);
  const view = state.views[state.index];
  if (!realistic) {
    fluoro.showImage = true;
    fluoro.setPose(null);
    for (const pose of freshPoses()) fluoro.updatePose(pose);
    setHint('');
  } else if (view && state.heldView === view.id) {
    fluoro.showImage = true;
    fluoro.setPose(null);
    for (const pose of state.heldPoses) fluoro.updatePose(pose);
    setHint('');
  } else {
    fluoro.showImage = false;
    fluoro.setPose(null);
    setHint('Press the pedal (space bar) for a shot');
  }
  fluoro.requestDraw();
}

function pedalDown() {
  if (state.mode !== 'realistic' || state.exposingSince || !state.views.length) return;
  // One shot: a pulse that captures the tool where it is now; the image then holds.
  state.exposingSince = performance.now();
  state.shots += 1;
  state.exposureS += PULSE_S;
  const view = state.views[state.index];
  live.send({ type: 'shot', view: view.id });
  state.heldPoses = freshPoses();
  const primary = primaryPose();
  state.heldPose = primary.pose?.visible && performance.now() - primary.at < NOT_SEEN_AFTER_MS ? primary.pose : null;
  state.heldView = view.id;
  fluoro.showShot();  // the server's image with the tools in it as metal
  $('#xray-on').classList.remove('hidden');
  $('#shot-button').classList.add('pressed');
  applyMode();
  renderCounters();
  setTimeout(() => {
    state.exposingSince = 0;
    $('#xray-on').classList.add('hidden');
    applyMode();
  }, PULSE_S * 1000);
}

function pedalUp() {
  $('#shot-button').classList.remove('pressed');
}

// ---- live messages ----

// Each tool's visible pose of the last NOT_SEEN_AFTER_MS (one pose per tool per instant).
function freshPoses(now = performance.now()) {
  return [...live.lastPoseByTool.values()]
    .filter((e) => e.pose.visible && now - e.at <= NOT_SEEN_AFTER_MS)
    .map((e) => e.pose);
}

// The pose the banners speak of: the primary tool's (the server's first), else the last of any.
function primaryPose() {
  const first = toolNames()[0];
  const entry = first !== undefined ? live.lastPoseByTool.get(first) : null;
  return entry ? { pose: entry.pose, at: entry.at } : { pose: live.lastPose, at: live.lastPoseAt };
}

live.addEventListener('pose', (e) => {
  if (state.mode === 'live') fluoro.updatePose(e.detail);
});

live.addEventListener('session', (e) => {
  const m = e.detail;
  if (m.event === 'started') {
    state.session = m;
    state.shots = 0;
    state.exposureS = 0;
    if (m.mode) setMode(m.mode, true);
  } else {
    state.session = null;
  }
  renderSession();
  renderCounters();
});

// The tool's shape comes from the server (GET /api/tools); PROBE until then.
// Reloaded when the socket (re)connects and when a set-up step changes the tool.
const reloadTools = () => loadTools().then(() => fluoro.requestDraw());
live.addEventListener('calibration', (e) => {
  if (e.detail.event === 'accepted' || e.detail.event === 'rolled_back') reloadTools();
});

live.addEventListener('open', () => {
  reloadTools();
  const view = state.views[state.index];
  if (view) live.send({ type: 'view', id: view.id });
});

function renderSession() {
  const tag = $('#session-tag');
  if (state.session) {
    tag.replaceChildren(el('div', { class: 'rec' }, '● REC'),
      el('div', {}, state.session.trainee || ''), el('div', { class: 'muted small' }, state.session.task || ''));
  } else {
    tag.replaceChildren();
  }
}

// ---- banners and the status strip (10 Hz) ----

// Under "tool not seen by cameras": how many markers each camera sees and
// the server's reason, so the trainee knows what to change.
let shownDetail = '';
function renderNotVisibleDetail(pose) {
  const d = describeNotVisible(pose, toolFor(pose?.tool).markers.length);
  const box = $('#not-visible-detail');
  const key = d ? `${d.counts}|${d.advice}|${d.reason}` : '';
  if (key === shownDetail) return;
  shownDetail = key;
  const text = d ? [d.counts, d.advice].filter(Boolean).join(' – ') : '';
  box.replaceChildren(...(text ? [text] : []), ...(d?.reason ? [el('span', { class: 'why' }, `(${d.reason})`)] : []));
  box.classList.toggle('hidden', !key || (!text && !d?.reason));
  box.dataset.reason = d?.reason || '';
}

function setHint(text) {
  const h = $('#hint');
  h.textContent = text;
  h.classList.toggle('hidden', !text);
}

function tick() {
  const now = performance.now();
  const primary = primaryPose();
  const poseAge = primary.at ? now - primary.at : Infinity;
  const notSeen = !primary.pose || !primary.pose.visible || poseAge > NOT_SEEN_AFTER_MS;
  $('#not-visible').classList.toggle('hidden', !notSeen);
  renderNotVisibleDetail(notSeen && poseAge <= NOT_SEEN_AFTER_MS ? primary.pose : null);
  document.body.dataset.toolVisible = notSeen ? 'false' : 'true';
  if (state.mode === 'live') fluoro.dropStalePoses(NOT_SEEN_AFTER_MS, now);

  // Live mode is continuous fluoroscopy: all of its time counts as exposure.
  const dt = (now - state.lastTick) / 1000;
  state.lastTick = now;
  if (state.mode === 'live' && state.views.length) state.exposureS += dt;
  renderCounters();

  const conn = $('#st-conn');
  conn.textContent = live.connected ? 'connected' : 'reconnecting…';
  conn.className = `dot ${live.connected ? 'dot-ok' : 'dot-bad'}`;

  const cams = live.lastCameras?.cameras || [];
  const camsAge = live.lastCamerasAt ? now - live.lastCamerasAt : Infinity;
  const stale = cams.filter(cameraIsStale);
  const staleBanner = $('#stale');
  let warn = '';
  if (!live.connected) warn = 'No connection to the station server – reconnecting…';
  else if (cams.length && camsAge > 3000) warn = 'Camera status is late – the server may be overloaded';
  else if (stale.length) {
    warn = stale.map((c) => (c.connected ? `camera ${c.name} stale` : `camera ${c.name} disconnected`)).join(' · ') +
      ' – check the agent (power, cable, network)';
  }
  staleBanner.textContent = warn;
  staleBanner.classList.toggle('hidden', !warn);
  const stCams = $('#st-cameras');
  stCams.textContent = cams.length ? `cameras ${cams.length - stale.length}/${cams.length} ok` : 'cameras –';
  stCams.className = `dot ${!cams.length ? 'dot-warn' : stale.length ? 'dot-bad' : 'dot-ok'}`;

  const rate = live.poseRate(now);
  $('#st-rate').textContent = `${rate} poses/s`;
  const lat = live.lastPose?.latency_us;
  $('#st-latency').textContent = Number.isFinite(lat) && rate > 0 ? `latency ${(lat / 1000).toFixed(1)} ms` : 'latency –';
}

// ---- keys and buttons ----

document.addEventListener('keydown', (e) => {
  if (isTyping(e) || e.ctrlKey || e.metaKey || e.altKey) return;
  if (e.code === 'Space' || e.key === ' ') {
    e.preventDefault();
    if (!e.repeat) pedalDown();
  } else if (/^[1-9]$/.test(e.key)) {
    selectView(Number(e.key) - 1);
  } else if (e.key === 'ArrowRight' || e.key === 'ArrowDown') {
    selectView((state.index + 1) % Math.max(1, state.views.length));
  } else if (e.key === 'ArrowLeft' || e.key === 'ArrowUp') {
    selectView((state.index - 1 + state.views.length) % Math.max(1, state.views.length));
  } else if ((e.key === 'm' || e.key === 'M') && !state.session) {
    setMode(state.mode === 'live' ? 'realistic' : 'live');
  } else if (e.key === 'f' || e.key === 'F') {
    if (document.fullscreenElement) document.exitFullscreen(); else document.documentElement.requestFullscreen?.();
  }
});
document.addEventListener('keyup', (e) => {
  if (e.code === 'Space' || e.key === ' ') pedalUp();
});
window.addEventListener('blur', pedalUp);
const shotButton = $('#shot-button');
shotButton.addEventListener('pointerdown', (e) => { e.preventDefault(); pedalDown(); });
shotButton.addEventListener('pointerup', pedalUp);
shotButton.addEventListener('pointerleave', pedalUp);
shotButton.addEventListener('pointercancel', pedalUp);

const toggleHelp = installShortcutHelp([
  ['1–9', 'select C-arm view'],
  ['← →', 'previous / next view'],
  ['space', 'pedal: take a shot (realistic mode)'],
  ['M', 'switch live / realistic mode (when no session runs)'],
  ['F', 'full screen'],
  ['?', 'show this list'],
]);
$('#help-button').addEventListener('click', () => toggleHelp());

// A registration solved on the dashboard moves every view's P: reload them.
live.addEventListener('registration', async () => {
  try {
    const views = await loadViews();
    if (!views.length) return;
    const id = state.views[state.index]?.id;
    state.views = views;
    const i = Math.max(0, views.findIndex((v) => v.id === id));
    state.index = i;
    fluoro.setView(views[i]);
    fluoro.requestDraw();
  } catch { /* the next event or a reload will pick it up */ }
});

// ---- start ----

async function init() {
  applyMode();
  renderCounters();
  live.start();
  setInterval(tick, 100);
  for (let attempt = 0; ; attempt++) {
    try {
      state.views = await loadViews();
      break;
    } catch (e) {
      setHint('Cannot load the C-arm views – retrying…');
      await new Promise((r) => setTimeout(r, Math.min(5000, 500 * 2 ** attempt)));
    }
  }
  setHint('');
  renderViewButtons();
  if (!state.views.length) {
    fluoro.showImage = false;
    fluoro.requestDraw();
    $('#angles').textContent = '';
    $('#view-name').textContent = '';
    setHint('No C-arm views: start station-server with a CT (--ct) to see fluoroscopy');
    document.body.dataset.ready = 'true';
    return;
  }
  const wanted = decodeURIComponent((location.hash.match(/view=([^&]+)/) || [])[1] || '');
  const i = Math.max(0, state.views.findIndex((v) => v.id === wanted));
  selectView(i, { send: false });
  if (live.connected && state.views.length) live.send({ type: 'view', id: state.views[state.index].id });
  document.body.dataset.ready = 'true';
}

init();
