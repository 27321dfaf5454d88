// Dashboard "Set-up" page (#/setup/STEP): the station's calibration done on
// the live cameras, step by step (docs/setup.md):
//   1 lenses (intrinsics) per camera   2 wand   3 world frame   4 tool tip
//   5 verification                     and the history with roll-back.
// Everything shown comes from the server (GET /api/captures, the jobs,
// /api/calibration/history), so a reload returns to where the technician
// was; the only thing kept in the browser is which job belongs to which step
// (localStorage), and that job's state is read back from the server.

import { api } from './api.js';
import { loadTools } from './geometry.js';
import { el, toast, fmtNumber, fmtDuration } from './ui.js';

export const STEPS = [
  { id: 'intrinsics', title: 'Lenses', kinds: ['intrinsics'] },
  { id: 'wand', title: 'Wand', kinds: ['wand'] },
  { id: 'frame', title: 'World frame', kinds: ['frame'] },
  { id: 'tool', title: 'Tool tip', kinds: ['pivot', 'tool'] },
  { id: 'verify', title: 'Verification', kinds: ['verify'] },
  { id: 'history', title: 'History', kinds: [] },
];
const STEP_OF_KIND = { board: 'intrinsics', intrinsics: 'intrinsics', wand: 'wand', frame: 'frame', pivot: 'tool', tool: 'tool', verify: 'verify' };
const JOBS_KEY = 'station.setup.jobs';
const enc = encodeURIComponent;

// ---- small pieces ----

/** The server's own words for a failed request ({"error": ...}), else our explanation. */
function errorText(err) {
  const server = err?.body && typeof err.body === 'object' ? err.body.error : '';
  return server ? `${server} (${err.status})` : err?.message || String(err);
}

function errorBox() {
  const box = el('div', { class: 'setup-error hidden', role: 'alert' });
  return {
    root: box,
    show(err, what = '') {
      box.textContent = `${what ? `${what}: ` : ''}${typeof err === 'string' ? err : errorText(err)}`;
      box.classList.remove('hidden');
    },
    clear() { box.textContent = ''; box.classList.add('hidden'); },
  };
}

/**
 * Runs an async action from a button: disabled while it runs, errors into
 * `errors`; `after` then sets the buttons from the new state.
 */
async function act(button, errors, what, fn, after = null) {
  const label = button.textContent;
  button.disabled = true;
  errors.clear();
  try {
    return await fn();
  } catch (err) {
    // A 401 has already sent the page back to the login form.
    if (err.status !== 401) errors.show(err, what);
    return undefined;
  } finally {
    button.disabled = false;
    button.textContent = label;
    after?.();
  }
}

function button(text, attrs = {}) {
  return el('button', { class: 'btn', type: 'button', ...attrs }, text);
}

function numberField(label, attrs) {
  const input = el('input', { type: 'number', class: 'num-input', ...attrs });
  return { input, root: el('label', {}, label, input) };
}

const jobMemory = {
  all() { try { return JSON.parse(localStorage.getItem(JOBS_KEY) || '{}') || {}; } catch { return {}; } },
  get(key) { return this.all()[key] || null; },
  set(key, value) {
    const all = this.all();
    if (value) all[key] = value; else delete all[key];
    localStorage.setItem(JOBS_KEY, JSON.stringify(all));
  },
};

const pct = (x) => (Number.isFinite(Number(x)) ? `${Math.round(100 * Number(x))} %` : '–');
const bytes = (n) => (!Number.isFinite(n) ? '–' : n > 1e6 ? `${(n / 1e6).toFixed(1)} MB` : `${Math.round(n / 1e3)} kB`);

// ---- the calibration card and job results ----

const METRIC_LABELS = {
  rms_px: 'reprojection RMS (px)', bundle_final_rms_px: 'bundle RMS (px)', samples: 'wand samples',
  length_mean_error_mm: 'wand length mean error (mm)', length_sd_mm: 'wand length SD (mm)', coverage: 'image coverage',
  frame_alignment_rms_mm: 'frame alignment RMS (mm)', frame_scale: 'frame scale', rmse_mm: 'tip RMSE (mm)',
  max_residual_mm: 'largest residual (mm)', poses_used: 'poses used', poses_rejected: 'poses rejected',
  rotation_spread_deg: 'rotation spread (°)', reconstruction_rms_mm: 'reconstruction RMS (mm)',
  images_used: 'images used', images_rejected: 'images rejected', jitter_rms_mm: 'jitter RMS (mm)',
  wand_error_mean_mm: 'wand length error mean (mm)', wand_error_sd_mm: 'wand length error SD (mm)',
  wand_error_p95_mm: 'wand length error p95 (mm)', repeatability_mm: 'touch repeatability (mm)',
  latency_ms: 'capture-to-pose latency (ms)',
};
const labelOf = (k) => METRIC_LABELS[k] || k.replace(/_/g, ' ');

function fmtValue(v) {
  if (typeof v === 'number') return Number.isInteger(v) ? String(v) : Math.abs(v) >= 100 ? v.toFixed(1) : Math.abs(v) >= 1 ? v.toFixed(3) : v.toPrecision(3);
  if (typeof v === 'boolean') return v ? 'yes' : 'no';
  if (v === null || v === undefined) return '–';
  if (Array.isArray(v) && v.every((x) => typeof x === 'number') && v.length <= 9) return v.map(fmtValue).join(', ');
  if (typeof v === 'object') return JSON.stringify(v).slice(0, 120);
  return String(v);
}

/** A calibration card (calib/card.h): pass/fail, per-camera RMS, metrics against thresholds, summary. */
export function renderCard(card) {
  if (!card || typeof card !== 'object') return el('div', { class: 'muted' }, 'No calibration card.');
  const thresholds = card.thresholds || {};
  const show = (k, v) => (k === 'coverage' ? pct(v) : fmtValue(v));
  const limitOf = (k) => (thresholds[`max_${k}`] !== undefined ? `≤ ${show(k, thresholds[`max_${k}`])}`
    : thresholds[`min_${k}`] !== undefined ? `≥ ${show(k, thresholds[`min_${k}`])}` : '');
  const cams = Array.isArray(card.cameras) ? card.cameras : [];
  const metrics = Object.entries(card.metrics || {});
  return el('div', { class: 'calib-card', 'data-pass': card.pass ? 'true' : 'false' },
    el('div', { class: 'card-head' }, el('strong', {}, `${card.command || 'calibration'} card`),
      el('span', { class: `badge ${card.pass ? 'ok' : 'bad'}`, 'data-k': 'card-pass' }, card.pass ? 'PASS' : 'FAIL')),
    cams.length ? el('table', { class: 'table compact' },
      el('thead', {}, el('tr', {}, el('th', {}, 'camera'), el('th', { class: 'num' }, 'RMS px'), el('th', { class: 'num' }, 'limit'),
        el('th', { class: 'num' }, 'observations'), el('th', {}, ''))),
      el('tbody', {}, cams.map((c) => el('tr', { 'data-camera': c.name },
        el('td', {}, c.name), el('td', { class: 'num' }, fmtNumber(c.rms_px, 2)), el('td', { class: 'num' }, fmtNumber(c.max_rms_px, 2)),
        el('td', { class: 'num' }, String(c.observations ?? '–')), el('td', { class: c.pass ? 'ok' : 'bad' }, c.pass ? 'pass' : 'fail'))))) : null,
    metrics.length ? el('dl', { class: 'metric-list' }, metrics.map(([k, v]) => [
      el('dt', {}, labelOf(k)), el('dd', { 'data-metric': k }, show(k, v),
        limitOf(k) ? el('span', { class: 'muted small' }, `  (${limitOf(k)})`) : null)])) : null,
    Array.isArray(card.summary) && card.summary.length
      ? el('ul', { class: 'card-summary' }, card.summary.map((line) => el('li', {}, line))) : null);
}

// Parameters fixed by the solver and why: [{"name"|"param","reason","corner_shift_px"}],
// ["k3: why"] or {"k3":"why"}.
function fixedList(fixed) {
  const rows = Array.isArray(fixed)
    ? fixed.map((f) => (f && typeof f === 'object' ? [f.name ?? f.param ?? '', f.reason ?? f.why ?? '', f.corner_shift_px] : [String(f), '']))
    : Object.entries(fixed || {}).map(([k, v]) => [k, typeof v === 'string' ? v : '']);
  if (!rows.length) return null;
  return el('div', { class: 'fixed-params' }, el('strong', {}, 'Fixed, not solved: '),
    el('ul', {}, rows.map(([p, why, shift]) => el('li', { 'data-fixed': p }, el('code', {}, p), why ? ` – ${why}` : '',
      Number.isFinite(shift) ? ` (moves the image corners by ${fmtNumber(shift, 2)} px)` : ''))));
}

// Lens parameters of an intrinsics result: `values`/`parameters`, else read from K and dist.
function lensValues(r) {
  if (r.values && typeof r.values === 'object') return r.values;
  if (r.parameters && typeof r.parameters === 'object') return r.parameters;
  if (!Array.isArray(r.K)) return null;
  const [k1, k2, p1, p2, k3] = Array.isArray(r.dist) ? r.dist : [];
  return { fx: r.K[0]?.[0], fy: r.K[1]?.[1], cx: r.K[0]?.[2], cy: r.K[1]?.[2], k1, k2, p1, p2, k3 };
}

function lensTable(values, sd) {
  const params = Object.keys(sd || values);
  return el('table', { class: 'table compact std-devs' },
    el('thead', {}, el('tr', {}, el('th', {}, 'parameter'), el('th', { class: 'num' }, 'value'), sd ? el('th', { class: 'num' }, '± 1 SD') : null)),
    el('tbody', {}, params.filter((p) => values?.[p] !== undefined || sd?.[p] !== undefined).map((p) => el('tr', { 'data-param': p },
      el('td', {}, p), el('td', { class: 'num' }, fmtValue(values?.[p])),
      sd ? el('td', { class: 'num' }, Number(sd[p]) === 0 ? 'fixed' : fmtValue(sd[p])) : null))));
}

// An array of flat objects (per camera, per image) as a small table.
function objectTable(key, rows) {
  const cols = [...new Set(rows.flatMap((r) => Object.keys(r)))].filter((c) => rows.some((r) => typeof r[c] !== 'object' || r[c] === null));
  return el('div', {}, el('strong', {}, labelOf(key)), el('table', { class: 'table compact', 'data-result': key },
    // Plain column names: METRIC_LABELS name card metrics ("samples" there are wand samples).
    el('thead', {}, el('tr', {}, cols.map((c) => el('th', {}, c.replace(/_/g, ' '))))),
    el('tbody', {}, rows.map((r) => el('tr', {}, cols.map((c) => el('td', {}, fmtValue(r[c]))))))));
}

const CORNERS = ['top-left', 'top-right', 'bottom-left', 'bottom-right'];

/**
 * A job's result: the lens parameters with their standard deviations, the
 * parameters fixed and why, the predicted corner error (intrinsics); per
 * camera / per image tables; the other fields as a list (nested objects one
 * level deep). The full calibration is left to the files.
 */
export function renderResult(result) {
  if (!result || typeof result !== 'object') return null;
  const parts = [];
  const sdKey = Object.keys(result).find((k) => /^(std_?devs?|stddevs?|sd|sigmas?|standard_deviations)$/i.test(k));
  const sd = sdKey && result[sdKey] && typeof result[sdKey] === 'object' ? result[sdKey] : null;
  const values = lensValues(result);
  if (sd || values) parts.push(lensTable(values, sd));
  const fixed = result.fixed ?? result.fixed_parameters;
  if (fixed) parts.push(fixedList(fixed));
  if (Array.isArray(result.corner_error_px) && result.corner_error_px.length === 4) {
    parts.push(el('div', { 'data-result': 'corner_error_px' }, el('strong', {}, 'Predicted error at the image corners: '),
      result.corner_error_px.map((e, i) => `${CORNERS[i]} ${fmtNumber(e, 2)}`).join(' · '), ' px'));
  }
  const skip = new Set([sdKey, 'fixed', 'fixed_parameters', 'values', 'parameters', 'card', 'calibration', 'K', 'dist', 'corner_error_px']);
  const list = [];
  for (const [k, v] of Object.entries(result)) {
    if (skip.has(k)) continue;
    if (Array.isArray(v) && v.length && v.every((x) => x && typeof x === 'object' && !Array.isArray(x))) {
      if (v.length <= 40) parts.push(objectTable(k, v));
    } else if (v && typeof v === 'object' && !Array.isArray(v)) {
      for (const [k2, v2] of Object.entries(v)) if (typeof v2 !== 'object' || v2 === null) list.push([`${k} ${k2}`.replace(/_/g, ' '), v2, `${k}.${k2}`]);
    } else if (!(Array.isArray(v) && (v.length > 9 || v.some((x) => typeof x === 'object')))) {
      list.push([labelOf(k), v, k]);
    }
  }
  if (list.length) parts.push(el('dl', { class: 'metric-list' }, list.map(([label, v, k]) => [el('dt', {}, label), el('dd', { 'data-result': k }, fmtValue(v))])));
  return el('div', { class: 'job-result' }, parts);
}

// ---- coverage heat map ----

/** Draws one camera's image-cell counts (CAPTURE.cameras[name].grid) as a heat map. */
export function drawHeatmap(canvas, grid) {
  const cols = Number(grid?.cols) || 8;
  const rows = Number(grid?.rows) || 6;
  const counts = Array.isArray(grid?.counts) ? grid.counts : [];
  const cell = 24;
  if (canvas.width !== cols * cell) canvas.width = cols * cell;
  if (canvas.height !== rows * cell) canvas.height = rows * cell;
  const g = canvas.getContext('2d');
  g.fillStyle = '#07090b';
  g.fillRect(0, 0, canvas.width, canvas.height);
  const max = Math.max(1, ...counts.map(Number).filter(Number.isFinite));
  let visited = 0;
  for (let r = 0; r < rows; r++) {
    for (let c = 0; c < cols; c++) {
      const n = Number(counts[r * cols + c]) || 0;
      if (n > 0) {
        visited++;
        // Log scale: one sample already shows, a well-filled cell is bright green.
        const a = 0.25 + 0.75 * Math.log1p(n) / Math.log1p(max);
        g.fillStyle = `rgba(62, 207, 122, ${a.toFixed(3)})`;
        g.fillRect(c * cell + 1, r * cell + 1, cell - 2, cell - 2);
      }
    }
  }
  g.strokeStyle = '#2a323d';
  g.lineWidth = 1;
  for (let c = 0; c <= cols; c++) { g.beginPath(); g.moveTo(c * cell + 0.5, 0); g.lineTo(c * cell + 0.5, canvas.height); g.stroke(); }
  for (let r = 0; r <= rows; r++) { g.beginPath(); g.moveTo(0, r * cell + 0.5); g.lineTo(canvas.width, r * cell + 0.5); g.stroke(); }
  canvas.dataset.cellsVisited = String(visited);
  canvas.dataset.cells = String(cols * rows);
}

// ---- page state: captures, history, cameras ----

function createState(ctx) {
  const S = {
    captures: [],            // newest first, as GET /api/captures
    history: { current: null, entries: [] },
    cameras: [],             // camera names
    boxes: new Set(),        // capture boxes to tell about a capture change
    lastEventAt: new Map(),  // capture id -> time of its last live message
    newest(kind, label) {
      return S.captures.find((c) => c.kind === kind && (label === undefined || (c.label || '') === label)) || null;
    },
    upsert(c) {
      if (!c || !c.id) return;
      const i = S.captures.findIndex((x) => x.id === c.id);
      if (i >= 0) S.captures[i] = { ...S.captures[i], ...c };
      else S.captures.unshift(c);
      for (const box of S.boxes) box.changed(S.captures.find((x) => x.id === c.id));
    },
    async loadHistory() {
      S.history = await api('/api/calibration/history');
      if (!Array.isArray(S.history?.entries)) S.history = { current: null, entries: [] };
      S.onHistory?.();
    },
    accepted(kinds) {
      return S.history.entries.find((e) => kinds.includes(e.kind)) || null;
    },
  };
  const onCapture = (e) => {
    const { type, ...c } = e.detail;
    S.lastEventAt.set(c.id, Date.now());
    S.upsert(c);
  };
  const onCalibration = (e) => {
    if (e.detail.event === 'accepted' || e.detail.event === 'rolled_back') S.loadHistory().catch(() => {});
    S.onJobEvent?.(e.detail);
  };
  ctx.live.addEventListener('capture', onCapture);
  ctx.live.addEventListener('calibration', onCalibration);
  // Polling where the live messages are late (the socket reconnecting).
  const poll = setInterval(async () => {
    for (const c of S.captures.filter((x) => x.state === 'recording')) {
      if (Date.now() - (S.lastEventAt.get(c.id) || 0) < 1500) continue;
      try { S.upsert(await api(`/api/captures/${enc(c.id)}`)); } catch { /* next time */ }
    }
  }, 1000);
  ctx.cleanup.push(() => {
    clearInterval(poll);
    ctx.live.removeEventListener('capture', onCapture);
    ctx.live.removeEventListener('calibration', onCalibration);
  });
  return S;
}

// ---- a capture: start, live progress per camera, stop ----

function captureBox(S, { kind, label, title, hint, maxDurationS = 120, sampleTarget = 0, extraBody = () => ({}) }) {
  const errors = errorBox();
  const start = button('Start capture', { class: 'btn btn-primary', 'data-action': 'start-capture' });
  const stop = button('Stop', { class: 'btn btn-danger', 'data-action': 'stop-capture' });
  const status = el('div', { class: 'capture-status mono', 'aria-live': 'polite' }, 'No capture yet.');
  const perCamera = el('div', { class: 'heatmaps' });
  const root = el('div', { class: 'card setup-capture', 'data-capture-kind': kind, 'data-capture-label': label || '' },
    el('div', { class: 'card-head' }, el('h3', {}, title), el('span', { class: 'badge', 'data-k': 'capture-state' }, 'none')),
    hint ? el('p', { class: 'hint' }, hint) : null,
    el('div', { class: 'row' }, start, stop), errors.root, status, perCamera);
  const box = { root, capture: S.newest(kind, label), errors };
  const heat = new Map();
  box.render = () => {
    const c = box.capture;
    const recording = c?.state === 'recording';
    start.disabled = recording;
    stop.disabled = !recording;
    root.dataset.state = c ? c.state : 'none';
    root.dataset.captureId = c?.id || '';
    const badge = root.querySelector('[data-k="capture-state"]');
    badge.textContent = !c ? 'none' : recording ? '● recording' : `stopped${c.stop_reason && c.stop_reason !== 'requested' ? ` (${c.stop_reason.replace('_', ' ')})` : ''}`;
    badge.className = `badge ${recording ? 'bad rec-badge' : c ? 'ok' : ''}`;
    if (!c) { status.textContent = 'No capture yet.'; return; }
    const multi = Number(c.samples_multi);
    status.replaceChildren(
      el('div', {}, `${c.id} · ${fmtDuration(Number(c.duration_s))} · ${c.frames ?? 0} frames · ${bytes(Number(c.bytes))}`,
        c.dropped_frames > 0 ? el('span', { class: 'warn' }, ` · ${c.dropped_frames} frames dropped (disk too slow?)`) : null),
      // data-value: the count itself (the text has a "2" of its own).
      el('div', { 'data-k': 'samples-multi', 'data-value': Number.isFinite(multi) ? String(multi) : '' }, `seen by 2 or more cameras: ${Number.isFinite(multi) ? multi : '–'}`,
        sampleTarget ? ` of ${sampleTarget} wanted` : ''),
      el('div', { 'data-k': 'volume-coverage' }, `workspace volume covered: ${c.volume_coverage === null || c.volume_coverage === undefined ? '– (no calibration in force yet)' : pct(c.volume_coverage)}`));
    for (const [name, cam] of Object.entries(c.cameras || {})) {
      if (!heat.has(name)) {
        const canvas = el('canvas', { class: 'heatmap', 'data-camera': name, role: 'img', 'aria-label': `${name} camera image coverage` });
        const caption = el('figcaption', {});
        heat.set(name, { canvas, caption });
        perCamera.append(el('figure', { class: 'heat-fig', 'data-camera': name }, canvas, caption));
      }
      const h = heat.get(name);
      drawHeatmap(h.canvas, cam.grid);
      h.caption.textContent = `${name}: ${cam.samples ?? 0} samples · ${pct(cam.coverage)} of the image`;
      h.caption.parentElement.dataset.samples = String(cam.samples ?? 0);
    }
  };
  box.changed = (c) => {
    if (!c || c.kind !== kind || (label !== undefined && (c.label || '') !== label)) return;
    // The box shows the newest capture of its kind; news of an older one changes nothing.
    if (S.newest(kind, label)?.id !== c.id) return;
    if (!box.capture || box.capture.id !== c.id) { heat.clear(); perCamera.replaceChildren(); }
    box.capture = c;
    box.render();
  };
  start.addEventListener('click', () => act(start, errors, 'Could not start the capture', async () => {
    const body = { kind, max_duration_s: maxDurationS, ...(label ? { label } : {}), ...extraBody() };
    const c = await api('/api/captures', { method: 'POST', body });
    S.lastEventAt.set(c.id, 0);
    S.upsert(c);
    toast(`Recording the ${title.toLowerCase()}…`, 'ok');
  }, box.render));
  stop.addEventListener('click', () => act(stop, errors, 'Could not stop the capture', async () => {
    S.upsert(await api(`/api/captures/${enc(box.capture.id)}/stop`, { method: 'POST' }));
  }, box.render));
  S.boxes.add(box);
  box.render();
  return box;
}

// ---- a solve: job progress, card, accept or redo ----

function jobElements(key, title, options) {
  const ui = {
    errors: errorBox(),
    solve: button('Solve', { class: 'btn btn-primary', 'data-action': 'solve' }),
    cancel: button('Cancel', { 'data-action': 'cancel' }),
    accept: button('Accept', { class: 'btn btn-primary', 'data-action': 'accept' }),
    redo: button('Redo', { 'data-action': 'redo' }),
    state: el('span', { class: 'badge', 'data-k': 'job-state' }, 'not solved'),
    progress: el('pre', { class: 'job-progress', 'aria-live': 'polite' }),
    result: el('div', { class: 'job-output' }),
  };
  ui.root = el('div', { class: 'card setup-job', 'data-job-key': key },
    el('div', { class: 'card-head' }, el('h3', {}, title), ui.state),
    options.length ? el('div', { class: 'row job-options' }, options) : null,
    el('div', { class: 'row' }, ui.solve, ui.cancel), ui.errors.root, ui.progress, ui.result,
    el('div', { class: 'row' }, ui.accept, ui.redo));
  return ui;
}

/** Shows a job (GET /api/calibration/jobs/{job}, or null) in its box. */
function renderJob(ui, job, accepted) {
  const st = job?.state;
  ui.root.dataset.state = accepted ? 'accepted' : st || 'none';
  ui.state.textContent = accepted ? 'accepted' : st || 'not solved';
  ui.state.className = `badge ${accepted ? 'ok' : st === 'failed' ? 'bad' : st === 'done' ? (job?.card?.pass === false ? 'warn' : 'ok') : ''}`;
  ui.solve.disabled = st === 'running';
  ui.cancel.classList.toggle('hidden', st !== 'running');
  ui.accept.classList.toggle('hidden', st !== 'done' || accepted);
  ui.redo.classList.toggle('hidden', !job);
  const lines = Array.isArray(job?.progress) ? job.progress.slice(-6) : [];
  ui.progress.textContent = lines.join('\n');
  ui.progress.classList.toggle('hidden', !lines.length);
  ui.result.replaceChildren();
  if (st === 'failed' && job.error) ui.errors.show(job.error, 'The solve failed');
  if (st === 'cancelled') ui.errors.show('Cancelled. Solve again, or Redo the capture.');
  if (job?.card) ui.result.append(renderCard(job.card));
  const r = renderResult(job?.result);
  if (r) ui.result.append(r);
}

function jobBox(S, ctx, { key, kind, title, body, before, options = [], onAccepted }) {
  const ui = jobElements(key, title, options);
  const { errors, solve, cancel, accept, redo, root } = ui;
  let job = null;
  let timer = null;
  const memo = () => jobMemory.get(key);
  // Accepted: the history names this job as an entry's source (or this browser accepted it).
  const render = () => renderJob(ui, job, !!job && (S.history.entries.some((e) => e.source_job === job.job) || !!memo()?.accepted));
  const follow = async () => {
    clearTimeout(timer);
    const m = memo();
    if (!m?.job) { job = null; render(); return; }
    try {
      job = await api(`/api/calibration/jobs/${enc(m.job)}`);
    } catch (err) {
      if (err.status === 404) { jobMemory.set(key, null); job = null; render(); return; }
      if (err.status === 401) return;
      errors.show(err, 'Could not read the solve');
    }
    render();
    if (job?.state === 'running') timer = setTimeout(follow, 500);
  };
  solve.addEventListener('click', () => act(solve, errors, 'Could not solve', async () => {
    if (before) await before();
    const b = body();
    const answer = await api('/api/calibration/solve', { method: 'POST', body: { kind, ...b } });
    jobMemory.set(key, { job: answer.job, capture: b.capture ?? null, kind });
    job = { job: answer.job, kind, state: 'running', progress: [] };
    render();
    follow();
  }, render));
  cancel.addEventListener('click', () => act(cancel, errors, 'Could not cancel', async () => {
    await api(`/api/calibration/jobs/${enc(job.job)}/cancel`, { method: 'POST' });
    follow();
  }, render));
  accept.addEventListener('click', () => act(accept, errors, 'Could not accept', async () => {
    const answer = await api(`/api/calibration/jobs/${enc(job.job)}/accept`, { method: 'POST' });
    jobMemory.set(key, { ...memo(), accepted: answer?.entry?.id || true });
    toast(kind === 'verify' ? `${title}: kept with the calibration in force` : `${title}: accepted, in force now`, 'ok');
    render();
    await S.loadHistory().catch(() => {});
    onAccepted?.(answer);
  }, render));
  redo.addEventListener('click', () => {
    jobMemory.set(key, null);
    job = null;
    errors.clear();
    render();
    root.closest('.setup-step')?.querySelector('[data-action="start-capture"]')?.focus();
  });
  const onJobEvent = (m) => { if (m.event === 'job' && job && m.job === job.job) follow(); };
  const prev = S.onJobEvent;
  S.onJobEvent = (m) => { prev?.(m); onJobEvent(m); };
  ctx.cleanup.push(() => clearTimeout(timer));
  follow();
  return { root, errors };
}

/** The newest stopped capture of a kind (and label), or an error saying what to record first. */
function stoppedCapture(S, kind, label, what) {
  const c = S.newest(kind, label);
  if (!c) throw new Error(`Record the ${what} first (Start capture, then Stop).`);
  return c;
}

async function stopIfRecording(S, c) {
  if (c && c.state === 'recording') S.upsert(await api(`/api/captures/${enc(c.id)}/stop`, { method: 'POST' }));
}

// ---- the steps ----

function stepIntro(title, lines) {
  return el('div', { class: 'step-intro' }, el('h2', {}, title), el('ol', { class: 'steps' }, lines.map((l) => el('li', {}, l))));
}

function intrinsicsStep(S, ctx) {
  const boardCols = numberField('board inner corners across', { id: 'board-cols', value: 9, min: 3, max: 30 });
  const boardRows = numberField('down', { id: 'board-rows', value: 6, min: 3, max: 30 });
  const square = numberField('square (mm)', { id: 'board-square', value: 25, min: 1, max: 200, step: 0.1 });
  const board = captureBox(S, { kind: 'board', title: 'Chessboard stills', maxDurationS: 600,
    hint: 'Start, then hold the chessboard still in front of a camera and press "Take still". Tilt it and cover the corners of the image: 10 to 20 stills per camera.' });
  const cams = el('div', { class: 'camera-grid setup-cameras' });
  const cameraCard = (name) => {
    const errors = errorBox();
    const file = el('input', { type: 'file', accept: '.json,application/json', class: 'file-input', id: `cam-file-${name}` });
    const loaded = el('div', { class: 'small', 'data-k': 'loaded' });
    const still = button(`Take still`, { 'data-action': 'take-still', 'data-camera': name });
    const count = el('span', { class: 'mono', 'data-k': 'stills' }, '0 stills');
    file.addEventListener('change', () => act(still, errors, `Could not load ${file.files[0]?.name || 'the file'}`, async () => {
      const f = file.files[0];
      if (!f) return;
      let json;
      try { json = JSON.parse(await f.text()); } catch (e) { throw new Error(`${f.name} is not JSON (${e.message}). Pick the .cam.json that calib intrinsics wrote.`); }
      await api(`/api/cameras/${enc(name)}/intrinsics`, { method: 'PUT', body: json });
      loaded.textContent = `${f.name} loaded${Number.isFinite(json.rms_px) ? ` · ${fmtNumber(json.rms_px, 2)} px` : ''}: kept for the wand solve.`;
      loaded.className = 'small ok';
      toast(`${name}: lens loaded from ${f.name}`, 'ok');
    }));
    still.addEventListener('click', () => act(still, errors, 'Could not take a still', async () => {
      if (!board.capture || board.capture.state !== 'recording') throw new Error('Start the chessboard capture first.');
      await api(`/api/captures/${enc(board.capture.id)}/stills`, { method: 'POST', body: { camera: name } });
      toast(`${name}: still requested`, 'info', 1500);
    }));
    const job = jobBox(S, ctx, {
      key: `intrinsics:${name}`, kind: 'intrinsics', title: `Solve ${name}`,
      before: () => stopIfRecording(S, board.capture),
      body: () => ({ capture: stoppedCapture(S, 'board', undefined, 'chessboard stills').id, camera: name,
        board: { cols: Number(boardCols.input.value), rows: Number(boardRows.input.value), square_mm: Number(square.input.value) } }),
    });
    const card = el('div', { class: 'card setup-camera', 'data-camera': name },
      el('div', { class: 'card-head' }, el('h3', {}, name)),
      el('label', { class: 'file-label' }, 'Load a .cam.json', file), loaded,
      el('div', { class: 'row' }, still, count), errors.root, job.root);
    const update = () => {
      const n = board.capture?.stills?.[name]?.length ?? 0;
      count.textContent = `${n} still${n === 1 ? '' : 's'}`;
      card.dataset.stills = String(n);
    };
    S.boxes.add({ changed: update });
    update();
    card.showKept = (lens) => {
      if (!lens || loaded.textContent) return;
      loaded.textContent = `Lens kept on the server for the wand solve: fx ${fmtNumber(lens.K?.[0]?.[0], 1)} px${Number.isFinite(lens.rms_px) ? ` · ${fmtNumber(lens.rms_px, 2)} px RMS` : ''}.`;
      loaded.className = 'small ok';
    };
    return card;
  };
  const cards = S.cameras.map(cameraCard);
  cams.append(...(cards.length ? cards : [el('div', { class: 'muted' }, 'No cameras known to the server yet: start the agents.')]));
  // The lenses already kept (loaded or solved earlier): GET /api/calibration/intrinsics, where the server has it.
  api('/api/calibration/intrinsics').then((kept) => {
    for (const card of cards) card.showKept(kept?.cameras?.[card.dataset.camera]);
  }).catch(() => { /* an older server: nothing to show */ });
  return el('div', {},
    stepIntro('1 · Lenses (intrinsics), per camera', [
      'If a camera has a lens file from the bench (calib intrinsics), load its .cam.json below and go to the wand.',
      'Otherwise: start the chessboard capture, take stills for every camera, then Solve each camera.',
      'Read the result: each parameter with its standard deviation; a parameter the stills cannot determine is fixed, with the reason.']),
    el('div', { class: 'row job-options' }, boardCols.root, boardRows.root, square.root), board.root, cams);
}

function wandStep(S, ctx) {
  const length = numberField('wand length (mm)', { id: 'wand-length', value: 250, min: 20, max: 2000, step: 0.1 });
  const cap = captureBox(S, { kind: 'wand', title: 'Wand capture', maxDurationS: 120,
    hint: 'Wave the wand slowly through the whole working volume. Watch the grids fill: dark cells are parts of a camera\u2019s image the wand has not visited yet.' });
  const job = jobBox(S, ctx, { key: 'wand', kind: 'wand', title: 'Solve the cameras', options: [length.root],
    before: () => stopIfRecording(S, cap.capture),
    body: () => ({ capture: stoppedCapture(S, 'wand', undefined, 'wand capture').id, wand_length_mm: Number(length.input.value) }) });
  return el('div', {},
    stepIntro('2 · Wand', ['Start the capture and wave the wand until every grid is green and "seen by 2 or more cameras" is in the hundreds.',
      'Stop, check the wand length, Solve.', 'Read the card: per-camera RMS, the wand length mean and SD, the coverage. Accept, or Redo with a new wave.']),
    cap.root, job.root);
}

function frameStep(S, ctx) {
  const mode = el('select', { id: 'frame-mode' }, el('option', { value: 'frame' }, 'calibration frame (frame.json)'),
    el('option', { value: 'ground' }, 'L-shaped ground plane (3 markers)'));
  // The L-square's arms as measured: the server labels its 3 markers by them.
  const xArm = numberField('x arm (mm)', { id: 'ground-x-arm', value: 250, min: 20, max: 2000, step: 0.1 });
  const yArm = numberField('y arm (mm)', { id: 'ground-y-arm', value: 200, min: 20, max: 2000, step: 0.1 });
  const height = numberField('marker centre height (mm)', { id: 'ground-height', value: 0, min: 0, max: 200, step: 0.1 });
  const groundFields = el('div', { class: 'ground-plane-fields', hidden: true }, xArm.root, yArm.root, height.root);
  mode.addEventListener('change', () => { groundFields.hidden = mode.value !== 'ground'; });
  const groundPlane = () => (mode.value !== 'ground' ? false : {
    origin_id: 1, x_id: 2, y_id: 3, x_arm_mm: Number(xArm.input.value), y_arm_mm: Number(yArm.input.value),
    marker_height_mm: Number(height.input.value) });
  const cap = captureBox(S, { kind: 'frame', title: 'Frame capture', maxDurationS: 60, sampleTarget: 30,
    hint: 'Put the frame (or the L-square) where the world origin should be, keep it still and let at least 30 stills be taken (about 2 s).' });
  const job = jobBox(S, ctx, { key: 'frame', kind: 'frame', title: 'Solve the world frame', options: [el('label', {}, 'reference', mode), groundFields],
    before: () => stopIfRecording(S, cap.capture),
    body: () => ({ capture: stoppedCapture(S, 'frame', undefined, 'frame capture').id, frame: 'default', ground_plane: groundPlane() }) });
  return el('div', {}, stepIntro('3 · World frame', ['Place the frame, Start, wait for 30 or more stills, Stop.', 'Solve, read the card, Accept.']), cap.root, job.root);
}

function toolStep(S, ctx) {
  const cap = captureBox(S, { kind: 'pivot', title: 'Pivot capture', maxDurationS: 60,
    hint: 'Rest the tool tip in the divot and rock the tool around it, in every direction, for about 20 s.' });
  const job = jobBox(S, ctx, { key: 'tool', kind: 'pivot', title: 'Solve the tip', before: () => stopIfRecording(S, cap.capture),
    body: () => ({ capture: stoppedCapture(S, 'pivot', undefined, 'pivot capture').id }),
    onAccepted: () => loadTools() });
  return el('div', {}, stepIntro('4 · Tool tip', ['Start, pivot the tool in the divot, Stop.', 'Solve: the tip and its RMSE; Accept saves tool.json and every screen draws the new tool.']), cap.root, job.root);
}

function verifyStep(S, ctx) {
  const length = numberField('wand length (mm)', { id: 'verify-wand-length', value: 250, min: 20, max: 2000, step: 0.1 });
  const tests = [
    // 12 s: the check needs >= 10 s between the first and the last tracked
    // pose, and the first frames after Start are not all tracked yet.
    { label: 'jitter', title: 'Jitter: 10 s at rest', maxDurationS: 12, hint: 'Lay the tool down where the trainee works and do not touch it: the capture stops itself after 12 s (10 s of rest are measured, with a margin).' },
    { label: 'wand', title: 'Wand over the volume', maxDurationS: 120, hint: 'Wave the wand through the whole working volume once more.' },
    { label: 'touch', title: 'Touch one point 10 times', maxDurationS: 120, hint: 'Touch the same divot with the tool tip 10 times, lifting it away in between.' },
  ];
  const boxes = tests.map((t) => captureBox(S, { kind: 'verify', ...t }));
  const job = jobBox(S, ctx, { key: 'verify', kind: 'verify', title: 'Verification report', options: [length.root],
    before: async () => { for (const b of boxes) await stopIfRecording(S, b.capture); },
    body: () => {
      const captures = Object.fromEntries(tests.map((t) => [t.label, stoppedCapture(S, 'verify', t.label, `${t.label} test`).id]));
      // Only the fields the verify solve takes (the server refuses any other).
      return { captures, wand_length_mm: Number(length.input.value) };
    } });
  return el('div', {}, stepIntro('5 · Verification', ['Record the three tests below, one after the other.', 'Solve: the pass/fail report is saved with the calibration.']),
    el('div', { class: 'verify-grid' }, boxes.map((b) => b.root)), job.root);
}

function historyStep(S) {
  const errors = errorBox();
  const body = el('tbody', {});
  const render = () => {
    const entries = S.history.entries;
    body.replaceChildren(...(entries.length ? entries.map((e) => {
      // The calibration and the tool each have one entry in force (`current`, `current_tool`).
      const current = e.id === S.history.current || e.id === S.history.current_tool;
      const back = button('Roll back', { class: 'btn btn-small', 'data-action': 'rollback', 'data-entry': e.id });
      let armed = 0;
      back.addEventListener('click', () => {
        if (!armed) {
          // A second press confirms: a roll-back changes what every screen tracks with.
          armed = setTimeout(() => { armed = 0; back.textContent = 'Roll back'; }, 5000);
          back.textContent = 'Press again to roll back';
          return;
        }
        clearTimeout(armed);
        act(back, errors, 'Could not roll back', async () => {
          await api('/api/calibration/rollback', { method: 'POST', body: { id: e.id } });
          toast(`Rolled back to ${e.id}`, 'ok');
          await S.loadHistory();
        });
      });
      const card = e.card || {};
      return el('tr', { 'data-entry': e.id, class: current ? 'current' : '' },
        el('td', { class: 'mono' }, e.id), el('td', {}, (e.created_utc || '').replace('T', ' ').replace('Z', ' UTC')),
        el('td', {}, e.kind || ''), el('td', { class: card.pass ? 'ok' : 'bad' }, card.pass === undefined ? '–' : card.pass ? 'pass' : 'fail'),
        el('td', { class: 'small summary' }, (card.summary || [])[0] || ''),
        // A verification report is kept beside the calibration it checked: nothing to put in force.
        el('td', {}, current ? el('span', { class: 'badge ok' }, 'in force') : e.kind === 'verify' ? el('span', { class: 'muted small' }, 'report') : back));
    }) : [el('tr', {}, el('td', { class: 'empty', colspan: 6 }, 'No calibrations yet: the station runs on the one it was started with.'))]));
  };
  S.onHistory = render;
  render();
  return el('div', {}, el('div', { class: 'step-intro' }, el('h2', {}, 'History'),
    el('p', { class: 'hint' }, 'Every accepted step is kept. Roll back puts an earlier one in force again, without a restart; press it twice.')), errors.root,
    el('div', { class: 'card table-card' }, el('table', { class: 'table', id: 'calibration-history' },
      el('thead', {}, el('tr', {}, ['id', 'created', 'step', 'card', 'summary', ''].map((h) => el('th', {}, h)))), body)));
}

const BUILDERS = { intrinsics: intrinsicsStep, wand: wandStep, frame: frameStep, tool: toolStep, verify: verifyStep, history: historyStep };

/** Where the technician is: a capture recording, else the first step not accepted yet. */
export function resumeStep(captures, entries) {
  const recording = (captures || []).find((c) => c.state === 'recording');
  if (recording && STEP_OF_KIND[recording.kind]) return STEP_OF_KIND[recording.kind];
  const has = (kinds) => (entries || []).some((e) => kinds.includes(e.kind));
  for (const step of STEPS.slice(0, 5)) {
    // Lenses loaded from files leave no history entry; a solved wand means they were there.
    if (step.id === 'intrinsics' && has(['wand'])) continue;
    if (!has(step.kinds)) return step.id;
  }
  return 'history';
}

function stepTabs(S, selected) {
  const tabs = el('div', { class: 'step-tabs', role: 'tablist', 'aria-label': 'Set-up steps' });
  STEPS.forEach((s, i) => {
    const done = s.id !== 'history' && !!S.accepted(s.kinds);
    const b = el('button', { class: `step-tab${s.id === selected ? ' active' : ''}${done ? ' done' : ''}`, type: 'button', role: 'tab', id: `step-tab-${s.id}`,
      'aria-selected': s.id === selected ? 'true' : 'false', 'aria-controls': 'setup-step', tabindex: s.id === selected ? '0' : '-1', 'data-step': s.id },
    s.id === 'history' ? '' : el('span', { class: 'step-n' }, done ? '✓' : String(i + 1)), s.title);
    b.addEventListener('click', () => { location.hash = `#/setup/${s.id}`; });
    tabs.append(b);
  });
  // Arrow keys move between the steps (the usual tablist keys); Enter / Space press the button.
  tabs.addEventListener('keydown', (e) => {
    const list = [...tabs.querySelectorAll('[role="tab"]')];
    const i = list.indexOf(document.activeElement);
    if (i < 0) return;
    const j = e.key === 'ArrowRight' ? (i + 1) % list.length : e.key === 'ArrowLeft' ? (i - 1 + list.length) % list.length
      : e.key === 'Home' ? 0 : e.key === 'End' ? list.length - 1 : -1;
    if (j < 0) return;
    e.preventDefault();
    list[j].focus();
  });
  return tabs;
}

export async function renderSetup(app, ctx, stepId) {
  const S = createState(ctx);
  try {
    const answer = await api('/api/captures');
    S.captures = Array.isArray(answer?.captures) ? answer.captures : [];
  } catch (err) {
    if (err.status === 404) {
      app.append(el('div', { class: 'card error-card', id: 'setup-unavailable' }, el('h2', {}, 'Set-up is not available on this server'),
        el('p', {}, `GET /api/captures answered 404: this station-server has no set-up routes. Update station-server, then reload this page.`)));
      return;
    }
    throw err;
  }
  await S.loadHistory();
  try {
    const cams = await api('/api/cameras');
    S.cameras = (Array.isArray(cams) ? cams : cams?.cameras || []).map((c) => c.name).filter(Boolean);
  } catch (err) {
    if (err.status === 401) throw err;
  }
  const step = STEPS.some((s) => s.id === stepId) ? stepId : resumeStep(S.captures, S.history.entries);
  const panel = el('section', { class: 'setup-step', id: 'setup-step', role: 'tabpanel', 'aria-labelledby': `step-tab-${step}`, 'data-step': step });
  panel.append(BUILDERS[step](S, ctx));
  let tabs = stepTabs(S, step);
  const prevHistory = S.onHistory;
  S.onHistory = () => {
    prevHistory?.();
    const next = stepTabs(S, step);
    tabs.replaceWith(next);
    tabs = next;
  };
  app.append(el('section', { class: 'section setup' }, tabs, panel));
  app.querySelector('.setup').dataset.ready = 'true';
  // Coming from a step tab (keyboard): keep the focus on it.
  if (stepId) app.querySelector(`#step-tab-${step}`)?.focus();
}
