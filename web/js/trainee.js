// Trainee view: the C-arm monitor. Live mode draws the tool continuously;
// realistic mode holds the last image and takes a new one while the pedal
// (space bar, foot switch sending a key, or the SHOT button) is pressed.

import { LiveSocket, cameraIsStale, describeNotVisible } from './live.js';
import { FluoroView } from './fluoro.js';
import { referenceText, watchReference } from './reference.js';
import { CarmControl, keyAngles, sameAngles, beamAngleDeg } from './carm.js';
import { loadViews } from './api.js';
import { angleReadout, orientationLetters, loadTools, toolFor, toolNames } from './geometry.js';
import { $, el, installShortcutHelp, isTyping, fmtNumber } from './ui.js';

const NOT_SEEN_AFTER_MS = 500;   // no pose this long = tool not seen
const PULSE_S = 0.2;             // one shot = one pulse (as the server's session metrics count it)

const params = new URLSearchParams(location.search);
const state = {
  views: [],
  index: 0,              // the preset shown; -1: the C-arm was moved off the presets
  custom: null,          // the rendered position shown when index is -1 (render.json)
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
const carm = new CarmControl({
  surface: $('#screen'),
  orbitalInput: $('#carm-orbital'),
  angularInput: $('#carm-angular'),
  onMove: (angles) => carmMoved(angles),
  onImage: (view) => carmImage(view),
  onSettled: (angles) => carmSettled(angles),
});
window.station = { live, fluoro, state, carm };   // for tests and the console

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
  const changed = i !== state.index || fluoro.view?.id !== state.views[i].id;
  state.index = i;
  state.custom = null;
  const view = state.views[i];
  carm.setAngles(view.angles);
  renderTargets();
  for (const b of document.querySelectorAll('.view-button')) b.classList.toggle('active', b.dataset.view === view.id);
  document.body.dataset.view = view.id;
  history.replaceState(null, '', `${location.pathname}${location.search}#view=${encodeURIComponent(view.id)}`);
  showAngles(view.angles, view.label || view.id);
  if (changed) {
    fluoro.setView(view);
    if (send) {
      live.send(viewMessage());
      // Live mode: each view change is one fluoro shot (spec section 2).
      if (state.mode === 'live') addShot(0);
    }
  }
  applyMode();
}

function showAngles(angles, name) {
  $('#angles').textContent = angleReadout(angles);
  $('#view-name').textContent = name;
  const letters = orientationLetters(angles);
  for (const side of ['left', 'right', 'top', 'bottom']) $(`#ori-${side}`).textContent = letters[side];
}

// ---- the C-arm moved by drag, keys or sliders (carm.js) ----

// The position shown: a preset's id, or the custom angles (what a held shot is compared with).
function positionKey() {
  if (state.index >= 0) return state.views[state.index]?.id ?? null;
  const a = carm.angles;
  return `custom@${a.orbital},${a.angular}`;
}

// The browser -> server `view` message (docs/interfaces.md): the preset or
// "custom", with the C-arm's angles either way.
function viewMessage() {
  const angles = state.index >= 0 ? state.views[state.index].angles : carm.angles;
  const id = state.index >= 0 ? state.views[state.index].id : 'custom';
  return { type: 'view', id, orbital: angles.orbital, angular: angles.angular };
}

function carmMoved(angles) {
  if (state.index >= 0) {
    state.index = -1;
    for (const b of document.querySelectorAll('.view-button')) b.classList.remove('active');
    document.body.dataset.view = 'custom';
  }
  const preset = state.views.find((v) => sameAngles(v.angles, angles));
  showAngles(angles, preset ? `${preset.label || preset.id} (moved)` : 'C-arm moved');
  renderTargets();
  applyMode();
}

function carmImage(view) {
  if (state.index >= 0) return;   // a preset was chosen meanwhile
  state.custom = view;
  fluoro.showRendered(view).then((shown) => { if (shown) applyMode(); });
}

function carmSettled(angles) {
  if (state.index >= 0 || !sameAngles(angles, carm.angles)) return;
  history.replaceState(null, '', `${location.pathname}${location.search}#orbital=${angles.orbital}&angular=${angles.angular}`);
  live.send(viewMessage());
  // Live mode: each position the C-arm stops at is one fluoro shot, as a view change is.
  if (state.mode === 'live') addShot(0);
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
  const key = positionKey();
  if (!realistic) {
    fluoro.showImage = true;
    fluoro.setPose(null);
    for (const pose of freshPoses()) fluoro.updatePose(pose);
    setHint('');
  } else if (key && state.heldView === key) {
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
  const message = viewMessage();
  live.send({ type: 'shot', view: message.id, orbital: message.orbital, angular: message.angular });
  state.heldPoses = freshPoses();
  const primary = primaryPose();
  state.heldPose = primary.pose?.visible && performance.now() - primary.at < NOT_SEEN_AFTER_MS ? primary.pose : null;
  state.heldView = positionKey();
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
  } else if (m.event === 'target_views') {
    if (state.session) state.session.target_views = m.target_views;
  } else {
    state.session = null;
  }
  renderTargets();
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
  if (state.views.length) live.send(viewMessage());
});

// The session's target views with how far the C-arm is from each now.
function renderTargets() {
  const box = $('#target-view');
  const targets = state.session?.target_views || [];
  box.classList.toggle('hidden', !targets.length);
  if (!targets.length) { box.replaceChildren(); return; }
  const at = state.index >= 0 ? state.views[state.index]?.angles : carm.angles;
  box.replaceChildren(el('div', { class: 'carm-title' }, 'Target view'), ...targets.map((t) => {
    const off = at ? beamAngleDeg(at, t) : null;
    const hit = off !== null && off <= t.tolerance_deg;
    return el('div', { class: hit ? 'hit' : '', 'data-off-deg': off === null ? '' : off.toFixed(2) },
      `${t.name}: ${angleReadout(t)}`, el('br'),
      el('span', { class: 'small' }, off === null ? '' : `${fmtNumber(off, 1)}° off${hit ? ' – within tolerance' : ''}`));
  }));
}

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
  // A focused C-arm slider takes its own arrow keys; the pedal and the rest still work.
  const slider = e.target?.type === 'range';
  if ((isTyping(e) && !(slider && !e.key.startsWith('Arrow'))) || e.ctrlKey || e.metaKey || e.altKey) return;
  const moved = keyAngles(carm.angles, e.key, e.shiftKey);
  if (e.code === 'Space' || e.key === ' ') {
    e.preventDefault();
    if (!e.repeat) pedalDown();
  } else if (/^[1-9]$/.test(e.key)) {
    selectView(Number(e.key) - 1);
  } else if (moved) {
    e.preventDefault();
    carm.moveTo(moved);
  } else if (e.key === 'PageDown') {
    e.preventDefault();
    selectView((state.index + 1) % Math.max(1, state.views.length));
  } else if (e.key === 'PageUp') {
    e.preventDefault();
    selectView(((state.index < 0 ? 0 : state.index) - 1 + state.views.length) % Math.max(1, state.views.length));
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
  ['1–9', 'select C-arm view (a preset)'],
  ['← →', 'orbital: towards RAO / LAO (Shift: 5°)'],
  ['↑ ↓', 'angular: towards cranial / caudal (Shift: 5°)'],
  ['PgUp PgDn', 'previous / next preset'],
  ['drag', 'on the image: move the C-arm'],
  ['space', 'pedal: take a shot (realistic mode)'],
  ['M', 'switch live / realistic mode (when no session runs)'],
  ['F', 'full screen'],
  ['?', 'show this list'],
]);
$('#help-button').addEventListener('click', () => toggleHelp());

// The reference tool on the phantom: tools follow it, and the trainee is
// told when it is not seen (the CT stays where the phantom was last seen).
watchReference(live, ({ state: refState, viewsFromWorld }) => {
  fluoro.viewsFromWorld = viewsFromWorld;
  const banner = $('#reference-lost');
  const text = refState === 'not_seen' ? referenceText(refState) : '';
  banner.textContent = text;
  banner.classList.toggle('hidden', !text);
  document.body.dataset.reference = refState;
  fluoro.requestDraw();
});

// A registration solved on the dashboard moves every view's P: reload them.
live.addEventListener('registration', async () => {
  try {
    const views = await loadViews();
    if (!views.length) return;
    state.views = views;
    if (state.index < 0) {
      carm.refresh();   // the custom position's P moved too: render.json again
      return;
    }
    const id = state.views[state.index]?.id;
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
  carm.enabled = true;
  const orbital = Number((location.hash.match(/orbital=(-?[\d.]+)/) || [])[1]);
  const angular = Number((location.hash.match(/angular=(-?[\d.]+)/) || [])[1]);
  if (Number.isFinite(orbital) && Number.isFinite(angular) && /orbital=/.test(location.hash)) {
    carm.moveTo({ orbital, angular }, { settleNow: true });
  } else if (live.connected) {
    live.send(viewMessage());
  }
  document.body.dataset.ready = 'true';
}

init();
