// Dashboard "Live" page: one card per camera, session control, and the live
// view with the current session's path traced over it.

import { api } from './api.js';
import { cameraIsStale, describeNotVisible } from './live.js';
import { toolFor } from './geometry.js';
import { el, toast, fmtDuration, fmtNumber } from './ui.js';
import { fluoroPanel } from './dash-common.js';
import { addColourTuning } from './dash-colour.js';
import { metricsOf, stateOf } from './sessions.js';
import { watchDrift } from './dash-drift.js';
import { targetViewField, targetViewLines } from './dash-carm.js';
import { referenceText, watchReference } from './reference.js';

const TASKS = [
  'Free navigation',
  'Touch the fiducial beads in order',
  'Reach the femoral head centre',
  'Trace the acetabular rim',
];

function cameraCard(name) {
  const f = (key, label) => el('div', { class: 'kv' }, el('span', { class: 'k' }, label), el('span', { class: 'v', 'data-k': key }, '–'));
  const card = el('div', { class: 'card camera-card', 'data-camera': name },
    el('div', { class: 'card-head' }, el('h3', {}, name), el('span', { class: 'badge', 'data-k': 'state' }, '–')),
    el('div', { class: 'camera-body' },
      el('div', { class: 'preview' }, el('img', { alt: `${name} preview`, class: 'hidden' }), el('span', { class: 'muted small preview-none' }, 'no preview')),
      el('div', { class: 'kvs' },
        f('fps', 'fps'), f('dropped', 'dropped frames'), f('markers', 'markers seen'),
        f('offset', 'clock offset'), f('age', 'last frame'), f('timestamps', 'timestamps'), f('calib', 'calibration'))),
    el('div', { class: 'small warn hidden', 'data-k': 'timestamps-note' }));
  return card;
}

// Where the agent's capture times come from (hello `timestamps`, issue 14):
// the sensor's exposure time, or the moment the frame reached the agent.
function showTimestampSource(card, source) {
  const v = card.querySelector('[data-k="timestamps"]');
  const note = card.querySelector('[data-k="timestamps-note"]');
  v.textContent = source === 'sensor' ? 'sensor' : source === 'arrival' ? 'arrival' : 'not said';
  v.className = `v ${source === 'sensor' ? 'ok' : source === 'arrival' ? 'warn' : ''}`;
  card.dataset.timestampSource = source || '';
  note.textContent = source === 'arrival'
    ? 'This camera gives no sensor timestamp: capture times are when frames arrived at the agent, less precise (a few ms of jitter), so moving poses pair less well.'
    : '';
  note.classList.toggle('hidden', source !== 'arrival');
}

function updateCameraCard(card, c, info) {
  const set = (k, v, cls) => {
    const n = card.querySelector(`[data-k="${k}"]`);
    n.textContent = v;
    if (cls !== undefined) n.className = `${n.classList.contains('badge') ? 'badge ' : 'v '}${cls}`;
  };
  const stale = cameraIsStale(c);
  set('state', !c.connected ? 'disconnected' : stale ? 'stale' : 'ok', !c.connected ? 'bad' : stale ? 'warn' : 'ok');
  card.dataset.state = !c.connected ? 'disconnected' : stale ? 'stale' : 'ok';
  set('fps', fmtNumber(c.fps, 1));
  set('dropped', String(c.dropped_frames ?? '–'), c.dropped_frames > 0 ? 'warn' : '');
  const seen = c.markers_seen;
  set('markers', seen === undefined ? '–' : `${seen} / 4`, seen >= 3 ? 'ok' : seen > 0 ? 'warn' : 'bad');
  set('offset', Number.isFinite(c.clock_offset_us) ? `${(c.clock_offset_us / 1000).toFixed(2)} ms` : '–');
  showTimestampSource(card, c.timestamp_source ?? c.timestamps ?? info?.timestamp_source);
  const age = c.last_frame_age_ms;
  set('age', age === undefined || age < 0 ? 'never' : age < 1000 ? `${Math.round(age)} ms ago` : `${(age / 1000).toFixed(1)} s ago`);
  const cardInfo = info?.calibration_card || info?.card || c.calibration_card || c.card;
  const rms = info?.rms_px ?? c.rms_px;
  if (cardInfo && typeof cardInfo === 'object') {
    const cam = (cardInfo.cameras || []).find((x) => x.name === c.name);
    const pass = cam ? cam.pass : cardInfo.pass;
    const when = cardInfo.created_utc ? ` · ${cardInfo.created_utc.replace('T', ' ').replace('Z', ' UTC')}` : '';
    set('calib', `${pass ? 'PASS' : 'FAIL'} · ${fmtNumber(cam?.rms_px ?? rms, 2)} px${when}`, pass ? 'ok' : 'bad');
  } else if (Number.isFinite(rms)) {
    set('calib', `${fmtNumber(rms, 2)} px rms`, rms <= 1 ? 'ok' : 'warn');
    card.querySelector('[data-k="calib"]').title = `${info?.model || c.model || ''} calibration, reprojection RMS; no calibration card on this server`;
  }
  // GET /api/cameras names the preview (`preview_url`, null without a recent
  // one); the `cameras` message has no preview field.
  const url = info?.preview_url;
  const img = card.querySelector('.preview img');
  if (url) {
    const src = `${url}${url.includes('?') ? '&' : '?'}t=${Date.now() >> 10}`;
    if (img.getAttribute('src') !== src) img.src = src;
    img.classList.remove('hidden');
    card.querySelector('.preview-none').classList.add('hidden');
  }
}

export async function renderLive(app, ctx) {
  let running = null;       // the running session object
  let poll = null;          // its metrics poll timer
  const camerasGrid = el('div', { class: 'camera-grid', id: 'cameras' });
  const panel = fluoroPanel(ctx, { id: 'live-fluoro', keys: true });
  const sessionBox = el('div', { class: 'card session-card', id: 'session-control' });
  // The reference tool on the phantom (reference.js): shown when one is defined.
  const refBadge = el('div', { class: 'badge hidden', id: 'reference-status', role: 'status', 'aria-live': 'polite' });
  app.append(
    el('section', { class: 'section live-grid' },
      el('div', { class: 'live-left' }, sessionBox, el('h2', { class: 'cameras-title' }, 'Cameras'), camerasGrid),
      el('div', { class: 'card live-card' }, el('div', { class: 'card-head' }, el('h3', {}, 'Live view'),
        el('span', { class: 'muted small', id: 'live-tip' }, '–')), refBadge, panel.root)));

  // Cameras: the list (calibration) from REST, the status from `cameras` messages.
  const cards = new Map();
  let infos = new Map();
  const drift = watchDrift(ctx, (name) => cards.get(name));  // bumped-camera warnings
  const showCameras = (list) => {
    if (!list.length && !cards.size) {
      camerasGrid.replaceChildren(el('div', { class: 'muted' }, 'No cameras in the calibration.'));
      return;
    }
    for (const c of list) {
      if (!cards.has(c.name)) {
        const card = cameraCard(c.name);
        card.closeTuner = addColourTuning(card, c.name);
        cards.set(c.name, card);
        if (cards.size === 1) camerasGrid.replaceChildren();
        camerasGrid.append(card);
      }
      updateCameraCard(cards.get(c.name), c, infos.get(c.name));
    }
  };
  const loadCameras = async () => {
    try {
      const list = await api('/api/cameras');
      infos = new Map(list.map((c) => [c.name, c]));
      showCameras(list);
      drift.update(list);
    } catch (err) {
      if (err.status !== 401 && !cards.size) camerasGrid.replaceChildren(el('div', { class: 'card error-card' }, err.message));
    }
  };
  camerasGrid.append(el('div', { class: 'muted' }, 'Loading cameras…'));
  await loadCameras();
  const camTimer = setInterval(loadCameras, 5000);
  // The periodic cameras message carries each camera's drift state too: the
  // warnings follow it at once (the REST poll above is for the calibration
  // and the signed preview URLs).
  const onCameras = (e) => {
    const list = e.detail.cameras || [];
    showCameras(list);
    drift.update(list.filter((c) => 'drift' in c));
  };
  ctx.live.addEventListener('cameras', onCameras);
  // Agent previews relayed by the server: {"type":"preview","camera","jpeg_base64",...}.
  const onPreview = (e) => {
    const m = e.detail;
    const card = cards.get(m.camera);
    if (!card || !m.jpeg_base64) return;
    const img = card.querySelector('.preview img');
    img.src = `data:image/jpeg;base64,${m.jpeg_base64}`;
    img.classList.remove('hidden');
    card.querySelector('.preview-none').classList.add('hidden');
  };
  ctx.live.addEventListener('preview', onPreview);
  if (ctx.live.lastCameras) showCameras(ctx.live.lastCameras.cameras || []);

  const stopReference = watchReference(ctx.live, ({ state, viewsFromWorld, tool, pending }) => {
    panel.fluoro.viewsFromWorld = viewsFromWorld;
    refBadge.textContent = state === 'tracking' ? `reference '${tool}' tracked: the CT follows the phantom` : referenceText(state, pending);
    refBadge.className = `badge ${state === 'tracking' ? 'ok' : 'warn'}${state === 'none' ? ' hidden' : ''}`;
    refBadge.dataset.state = state;
    panel.fluoro.requestDraw();
  });

  // Live view: the tool and the running session's path.
  const path = { points: [], color: 'rgba(0, 190, 255, 0.95)', width: 2.5 };
  panel.fluoro.paths = [path];
  const onPose = (e) => {
    const p = e.detail;
    panel.fluoro.updatePose(p);  // one pose per tool (spec section 6)
    if (p.visible) $tip.textContent = `tip ${p.tip.map((x) => x.toFixed(1)).join(', ')} mm · rms ${fmtNumber(p.rms_mm, 2)} mm`;
    else {
      // Why not: the server's reason and each camera's marker count (spec section 6).
      const d = describeNotVisible(p, toolFor(p.tool).markers.length);
      $tip.textContent = ['tool not seen by cameras', d.reason, d.counts].filter(Boolean).join(' · ');
      $tip.title = d.advice || '';
    }
    $tip.dataset.reason = p.visible ? '' : (p.reason || '');
    $tip.classList.toggle('bad', !p.visible);
    if (running && p.visible) {
      path.points.push(p.tip);
      if (path.points.length > 20000) path.points.splice(0, path.points.length - 20000);
    }
  };
  const $tip = app.querySelector('#live-tip');
  ctx.live.addEventListener('pose', onPose);

  // Session control.
  let targetField = null;   // the new-session form's target view (dash-carm.js)
  const renderControl = () => {
    sessionBox.replaceChildren();
    if (running) {
      const m = metricsOf(running);
      const started = m.started ? m.started / 1000 : Date.now();
      const elapsed = el('div', { class: 'big-number', id: 'session-elapsed' }, fmtDuration((Date.now() - started) / 1000));
      const shots = el('div', { class: 'big-number', id: 'session-shots', title: 'shots so far (final count with the metrics at stop)' }, m.shots === null ? (liveShots ? String(liveShots) : '–') : String(m.shots));
      const stop = el('button', { class: 'btn btn-danger btn-big', id: 'stop-session' }, 'Stop session');
      stop.addEventListener('click', () => stopSession(stop));
      sessionBox.append(
        el('div', { class: 'card-head' }, el('h3', {}, 'Session'), el('span', { class: 'badge bad rec-badge' }, '● recording')),
        el('div', { class: 'session-who' }, el('div', { class: 'trainee', id: 'session-trainee' }, running.trainee || '–'),
          el('div', { class: 'muted' }, `${running.task || ''}${running.mode ? ` · ${running.mode} mode` : ''}`),
          running.target_views?.length ? el('ul', { class: 'target-list', id: 'session-targets' }, targetViewLines(running.target_views, { scored: false })) : null),
        el('div', { class: 'session-numbers' },
          el('div', {}, el('div', { class: 'tile-label' }, 'elapsed'), elapsed),
          el('div', {}, el('div', { class: 'tile-label' }, 'shots'), shots)),
        stop);
      sessionBox.dataset.state = 'running';
      sessionBox.dataset.sessionId = String(running.id);
      const t = setInterval(() => { elapsed.textContent = fmtDuration((Date.now() - started) / 1000); }, 250);
      ctx.cleanup.push(() => clearInterval(t));
    } else {
      const trainee = el('input', { type: 'text', id: 'trainee', name: 'trainee', placeholder: 'e.g. Dr A. Novak', list: 'trainee-names', required: true, autocomplete: 'off' });
      const task = el('input', { type: 'text', id: 'task', name: 'task', list: 'task-names', value: TASKS[0] });
      const mode = el('select', { id: 'mode', name: 'mode' }, el('option', { value: 'live' }, 'live – tool drawn continuously'), el('option', { value: 'realistic' }, 'realistic – shots with the pedal'));
      const start = el('button', { class: 'btn btn-primary btn-big', type: 'submit', id: 'start-session' }, 'Start session');
      targetField = targetViewField(ctx.views || []);
      const message = el('div', { class: 'form-message hidden', role: 'alert' });
      const form = el('form', { class: 'session-form', id: 'session-form' },
        el('label', {}, 'Trainee', trainee), el('label', {}, 'Task', task), el('label', {}, 'Mode', mode), targetField.root, message, start,
        el('datalist', { id: 'trainee-names' }), el('datalist', { id: 'task-names' }, TASKS.map((t) => el('option', { value: t }))));
      form.addEventListener('submit', (e) => { e.preventDefault(); startSession(form, start, message); });
      sessionBox.append(el('div', { class: 'card-head' }, el('h3', {}, 'New session'), el('span', { class: 'badge' }, 'idle')), form);
      sessionBox.dataset.state = 'idle';
      delete sessionBox.dataset.sessionId;
      fillTraineeNames(form.querySelector('#trainee-names'));
    }
  };

  const fillTraineeNames = async (list) => {
    try {
      const all = await api('/api/sessions');
      const names = [...new Set(all.map((s) => s.trainee).filter(Boolean))];
      list.replaceChildren(...names.map((n) => el('option', { value: n })));
    } catch { /* the list is a convenience */ }
  };

  const startSession = async (form, button, message) => {
    const trainee = form.trainee.value.trim();
    const task = form.task.value.trim();
    const mode = form.mode.value;
    if (!trainee) {
      message.textContent = 'Type the trainee\'s name first.';
      message.classList.remove('hidden');
      form.trainee.focus();
      return;
    }
    button.disabled = true;
    button.textContent = 'Starting…';
    try {
      const target_views = targetField ? targetField.value() : [];
      const created = await api('/api/sessions', { method: 'POST', body: { trainee, task, mode, ...(target_views.length ? { target_views } : {}) } });
      const id = created?.id ?? created?.session?.id;
      if (id === undefined) throw new Error('The server did not return a session id.');
      const startedAnswer = await api(`/api/sessions/${encodeURIComponent(id)}/start`, { method: 'POST' });
      running = { ...created, ...(startedAnswer && typeof startedAnswer === 'object' ? startedAnswer : {}), id, trainee, task, mode };
      liveShots = 0;
      if (!metricsOf(running).started) running.started_us = Date.now() * 1000;
      path.points = [];
      toast(`Recording ${trainee}: ${task}`, 'ok');
      renderControl();
      startPolling();
    } catch (err) {
      message.textContent = `Could not start the session. ${err.message}`;
      message.classList.remove('hidden');
      button.disabled = false;
      button.textContent = 'Start session';
    }
  };

  const stopSession = async (button) => {
    if (!running) return;
    button.disabled = true;
    button.textContent = 'Stopping…';
    // The status poll may see the stop land before its answer does.
    stopPolling();
    const { id, trainee: who } = running;
    try {
      const answer = await api(`/api/sessions/${encodeURIComponent(id)}/stop`, { method: 'POST' });
      let done = answer && typeof answer === 'object' && answer.id !== undefined ? answer : null;
      if (!done) { try { done = await api(`/api/sessions/${encodeURIComponent(id)}`); } catch { done = null; } }
      const m = metricsOf(done || {});
      running = null;
      stopPolling();
      renderControl();
      // 202 "stopping": the database is away; the samples are written when it is back.
      const saved = stateOf(done || {}) === 'stopping'
        ? `Session of ${who} stopped; its samples are written when the database is back`
        : `Session of ${who} saved`;
      const t = toast(el('span', {}, saved,
        m.pathLength !== null ? ` · path ${fmtNumber(m.pathLength, 0)} mm` : '',
        m.duration !== null ? ` · ${fmtDuration(m.duration)}` : '', ' · ',
        el('a', { href: `#/session/${encodeURIComponent(id)}` }, 'review')), 'ok', 8000);
      t.dataset.sessionId = String(id);
    } catch (err) {
      toast(`Could not stop the session: ${err.message}`, 'error');
      startPolling();
      button.disabled = false;
      button.textContent = 'Stop session';
    }
  };

  const startPolling = () => {
    stopPolling();
    poll = setInterval(async () => {
      if (!running) return;
      try {
        const s = await api(`/api/sessions/${encodeURIComponent(running.id)}`);
        if (s && stateOf(s) === 'stopped') {
          running = null; stopPolling(); renderControl();
          toast('The session was stopped elsewhere.', 'info');
          return;
        }
        const shots = metricsOf(s).shots;
        const node = sessionBox.querySelector('#session-shots');
        if (node && shots !== null) node.textContent = String(shots);
      } catch { /* keep the last numbers */ }
    }, 1000);
  };
  const stopPolling = () => { if (poll) clearInterval(poll); poll = null; };

  // If the server relays the trainee's browser messages ({"type":"view"} /
  // {"type":"shot"}), follow the trainee's view and count shots live; the
  // session's own count arrives with its metrics when it stops.
  let liveShots = 0;
  const onTraineeView = (e) => {
    const id = e.detail.id ?? e.detail.view;
    const i = ctx.views.findIndex((v) => v.id === id);
    if (i >= 0 && i !== panel.index) panel.select(i);
    if (running && (running.mode || 'live') === 'live') bumpShots();
  };
  const onTraineeShot = () => { if (running && running.mode === 'realistic') bumpShots(); };
  const bumpShots = () => {
    liveShots += 1;
    const node = sessionBox.querySelector('#session-shots');
    if (node) node.textContent = String(liveShots);
  };
  ctx.live.addEventListener('view', onTraineeView);
  ctx.live.addEventListener('shot', onTraineeShot);

  // Session events from other dashboards / the server.
  const onSession = async (e) => {
    const m = e.detail;
    if (m.event === 'stopped' && running && String(m.id) === String(running.id)) {
      running = null; stopPolling(); renderControl();
    }
  };
  ctx.live.addEventListener('session', onSession);

  // A session already running (started before this page opened)?
  try {
    const list = await api('/api/sessions');
    running = list.find((s) => stateOf(s) === 'running') || null;
    if (running) {
      try {
        const samples = await api(`/api/sessions/${encodeURIComponent(running.id)}/path`);
        path.points = samples.map((r) => r.tip).filter(Array.isArray);
      } catch { /* the live trace starts now */ }
      startPolling();
    }
  } catch (err) {
    if (err.status === 401) throw err;
    toast(`Sessions unavailable: ${err.message}`, 'error');
  }
  renderControl();

  const onKey = (e) => {
    if (e.target && /INPUT|TEXTAREA|SELECT/.test(e.target.tagName)) return;
    if ((e.key === 'n' || e.key === 'N') && !running) { e.preventDefault(); sessionBox.querySelector('#trainee')?.focus(); }
  };
  document.addEventListener('keydown', onKey);

  ctx.cleanup.push(() => {
    clearInterval(camTimer);
    for (const card of cards.values()) card.closeTuner();
    drift.stop();
    stopReference();
    stopPolling();
    ctx.live.removeEventListener('cameras', onCameras);
    ctx.live.removeEventListener('preview', onPreview);
    ctx.live.removeEventListener('pose', onPose);
    ctx.live.removeEventListener('session', onSession);
    ctx.live.removeEventListener('view', onTraineeView);
    ctx.live.removeEventListener('shot', onTraineeShot);
    document.removeEventListener('keydown', onKey);
  });
}
