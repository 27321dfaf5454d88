// Dashboard session pages: the sortable list, the review (replay on a
// timeline, speed over time, the path in each view, downloads) and the
// side-by-side comparison of two sessions of one trainee.

import { api } from './api.js';
import { el, toast, fmtDuration, fmtNumber, fmtTime } from './ui.js';
import { fluoroPanel, download, tile } from './dash-common.js';
import { FluoroView } from './fluoro.js';
import { LinePlot } from './plot.js';
import { metricsOf, stateOf, pathSeries, indexAt } from './sessions.js';
import { carmCard } from './dash-carm.js';

const COLUMNS = [
  { key: 'trainee', label: 'Trainee', get: (s) => s.trainee || '', fmt: (v) => v },
  { key: 'task', label: 'Task', get: (s) => s.task || '', fmt: (v) => v },
  { key: 'when', label: 'Date', get: (s, m) => m.started || m.created || 0, fmt: (v) => fmtTime(v) },
  { key: 'duration', label: 'Duration', get: (s, m) => m.duration, fmt: (v) => fmtDuration(v), num: true },
  { key: 'pathLength', label: 'Path (mm)', get: (s, m) => m.pathLength, fmt: (v) => fmtNumber(v, 0), num: true },
  { key: 'shots', label: 'Shots', get: (s, m) => m.shots, fmt: (v) => fmtNumber(v, 0), num: true },
  { key: 'exposure', label: 'Exposure (s)', get: (s, m) => m.exposure, fmt: (v) => fmtNumber(v, 1), num: true },
  { key: 'smoothness', label: 'Smoothness', get: (s, m) => m.smoothness, fmt: (v) => fmtNumber(v, 2), num: true },
  { key: 'station', label: 'Station', get: (s) => s.station || '', fmt: (v) => v },
  { key: 'state', label: 'State', get: (s) => stateText(s), fmt: (v) => v },
];

// The state, with what a database outage cost or holds (docs/scaling.md).
function stateText(s) {
  let text = stateOf(s);
  if (s.samples_lost > 0) text += ` · ${s.samples_lost} samples lost`;
  if (s.recorder && s.recorder.buffered > 0) text += ` · ${s.recorder.buffered} buffered`;
  return text;
}

async function listSessions() {
  return api('/api/sessions');
}

export async function renderSessions(app, ctx) {
  const sessions = await listSessions();
  const sortState = JSON.parse(sessionStorage.getItem('station.sort') || '{"key":"when","dir":-1}');
  const selected = new Set();
  const filter = el('input', { type: 'search', id: 'session-filter', placeholder: 'Filter by trainee or task', value: sessionStorage.getItem('station.filter') || '' });
  // A centre's stations share one database: pick one, or all of them.
  const stations = [...new Set(sessions.map((s) => s.station || ''))].sort();
  const stationPick = el('select', { id: 'session-station', 'aria-label': 'Station' },
    el('option', { value: '' }, 'All stations'),
    ...stations.map((name) => el('option', { value: name }, name || '(unnamed)')));
  stationPick.value = stations.includes(sessionStorage.getItem('station.station')) ? sessionStorage.getItem('station.station') : '';
  if (stations.length < 2) stationPick.hidden = true;
  const compareBtn = el('button', { class: 'btn', id: 'compare', disabled: true }, 'Compare selected (0/2)');
  const table = el('table', { class: 'table sessions-table', id: 'sessions' });
  app.append(el('section', { class: 'section' },
    el('div', { class: 'section-head' }, el('h2', {}, 'Sessions'), el('div', { class: 'row' }, filter, stationPick, compareBtn)),
    el('div', { class: 'card table-card' }, table)));

  const rows = sessions.map((s) => ({ s, m: metricsOf(s) }));
  const draw = () => {
    const q = filter.value.trim().toLowerCase();
    sessionStorage.setItem('station.filter', filter.value);
    sessionStorage.setItem('station.station', stationPick.value);
    const col = COLUMNS.find((c) => c.key === sortState.key) || COLUMNS.find((c) => c.key === 'when');
    const shown = rows.filter(({ s }) => (!q || `${s.trainee} ${s.task} ${s.station || ''}`.toLowerCase().includes(q))
      && (stationPick.hidden || !stationPick.value || (s.station || '') === stationPick.value));
    shown.sort((a, b) => {
      const va = col.get(a.s, a.m), vb = col.get(b.s, b.m);
      if (va === null || va === undefined) return 1;
      if (vb === null || vb === undefined) return -1;
      return (typeof va === 'number' ? va - vb : String(va).localeCompare(String(vb))) * sortState.dir;
    });
    const head = el('tr', {}, el('th', { class: 'narrow' }, ''), COLUMNS.map((c) => el('th', {
      class: `${c.num ? 'num ' : ''}sortable${c.key === sortState.key ? (sortState.dir > 0 ? ' asc' : ' desc') : ''}`,
      'data-sort': c.key, tabindex: 0, title: `Sort by ${c.label.toLowerCase()}`,
      onclick: () => { sortState.dir = sortState.key === c.key ? -sortState.dir : (c.num ? 1 : 1); sortState.key = c.key; sessionStorage.setItem('station.sort', JSON.stringify(sortState)); draw(); },
      onkeydown: (e) => { if (e.key === 'Enter') e.target.click(); },
    }, c.label)));
    const body = shown.map(({ s, m }) => {
      const box = el('input', { type: 'checkbox', 'aria-label': 'select for comparison', checked: selected.has(String(s.id)) });
      box.addEventListener('click', (e) => e.stopPropagation());
      box.addEventListener('change', () => {
        const id = String(s.id);
        if (box.checked) {
          const other = [...selected].map((x) => rows.find((r) => String(r.s.id) === x)?.s).find(Boolean);
          if (other && other.trainee !== s.trainee) {
            box.checked = false;
            toast(`Compare needs two sessions of the same trainee (${other.trainee}). Untick the first one to pick another trainee.`, 'error');
            return;
          }
          if (selected.size >= 2) { box.checked = false; toast('Two sessions at most: untick one first.', 'info'); return; }
          selected.add(id);
        } else selected.delete(id);
        compareBtn.disabled = selected.size !== 2;
        compareBtn.textContent = `Compare selected (${selected.size}/2)`;
      });
      const tr = el('tr', { class: 'clickable', 'data-session-id': String(s.id), tabindex: 0, title: 'Open the review',
        onclick: () => { location.hash = `#/session/${encodeURIComponent(s.id)}`; },
        onkeydown: (e) => { if (e.key === 'Enter') location.hash = `#/session/${encodeURIComponent(s.id)}`; } },
      el('td', { class: 'narrow' }, box),
      COLUMNS.map((c) => {
        const v = c.get(s, m);
        const td = el('td', { class: c.num ? 'num' : '', 'data-col': c.key }, c.fmt(v));
        if (c.key === 'state') td.append(); // plain text
        return td;
      }));
      return tr;
    });
    table.replaceChildren(el('thead', {}, head), el('tbody', {}, body.length ? body : el('tr', {}, el('td', { colspan: COLUMNS.length + 1, class: 'muted empty' },
      rows.length ? 'No session matches the filter.' : 'No sessions yet. Start one on the Live page (key L).'))));
  };
  filter.addEventListener('input', draw);
  stationPick.addEventListener('change', draw);
  compareBtn.addEventListener('click', () => {
    const [a, b] = [...selected];
    location.hash = `#/compare/${encodeURIComponent(a)}/${encodeURIComponent(b)}`;
  });
  draw();
}

function metricTiles(m) {
  return el('div', { class: 'tiles', id: 'metrics' },
    tile('Duration', fmtDuration(m.duration), { id: 'm-duration' }),
    tile('Path length', fmtNumber(m.pathLength, 0, 'mm'), { id: 'm-path' }),
    tile('Mean speed', fmtNumber(m.meanSpeed, 1, 'mm/s'), { id: 'm-mean-speed' }),
    tile('Peak speed', fmtNumber(m.peakSpeed, 0, 'mm/s'), { id: 'm-peak-speed' }),
    tile('Smoothness', fmtNumber(m.smoothness, 2), { id: 'm-smoothness', hint: 'jerk-based smoothness as the server computes it (docs/sessions.md)' }),
    tile('Shots', fmtNumber(m.shots, 0), { id: 'm-shots' }),
    tile('Exposure', fmtNumber(m.exposure, 1, 's'), { id: 'm-exposure' }),
    tile('Tool visible', m.visible === null ? '–' : `${fmtDuration(m.visible)}`, { id: 'm-visible' }),
    m.closest !== null ? tile('Closest approach', fmtNumber(m.closest, 1, 'mm'), { id: 'm-closest' }) : null,
    m.timePerView ? Object.entries(m.timePerView).map(([v, sec]) => tile(`time in ${v}`, fmtDuration(Number(sec)))) : null,
    m.interrupted ? tile('Note', 'interrupted', { hint: 'closed by crash recovery at its last sample' }) : null);
}

async function loadSession(id) {
  const [session, samples] = await Promise.all([
    api(`/api/sessions/${encodeURIComponent(id)}`),
    api(`/api/sessions/${encodeURIComponent(id)}/path`).catch((err) => { if (err.status === 401) throw err; toast(`Path unavailable: ${err.message}`, 'error'); return []; }),
  ]);
  return { session, series: pathSeries(samples) };
}

/** Small path-only views, one per C-arm view, with a moving position mark. */
function pathThumbnails(ctx, series, { color = 'rgba(0,190,255,0.95)' } = {}) {
  const grid = el('div', { class: 'thumb-grid', id: 'path-views' });
  const views = ctx.views.map((v) => {
    const canvas = el('canvas', { class: 'thumb', width: v.width || 512, height: v.height || 512, 'data-view': v.id });
    const f = new FluoroView(canvas);
    f.paths = [{ points: series.tip, color, width: 7 }];
    f.cacheStatic = true;
    f.setView(v);
    grid.append(el('figure', { class: 'thumb-fig' }, canvas, el('figcaption', {}, v.label || v.id)));
    return f;
  });
  if (!ctx.views.length) grid.append(el('div', { class: 'muted' }, 'No C-arm views on this server: the path cannot be drawn over fluoroscopy.'));
  return { grid, views };
}

export async function renderReview(app, ctx, id) {
  const { session, series } = await loadSession(id);
  const m = metricsOf(session);
  const panel = fluoroPanel(ctx, { id: 'replay-fluoro', keys: true });
  const trail = { points: [], color: 'rgba(0,190,255,0.9)', width: 2.5 };
  panel.fluoro.paths = [trail];
  const n = series.t.length;
  const tEnd = n ? series.t[n - 1] : 0;

  const play = el('button', { class: 'btn btn-primary', id: 'play', title: 'Play / pause (space)' }, '▶ Play');
  const scrub = el('input', { type: 'range', id: 'scrub', min: 0, max: Math.max(0.001, tEnd), step: 0.01, value: 0, class: 'scrub', 'aria-label': 'replay time' });
  const timeLabel = el('span', { class: 'mono', id: 'replay-time' }, `0.0 / ${tEnd.toFixed(1)} s`);
  const rate = el('select', { id: 'replay-rate', 'aria-label': 'replay speed' }, ['0.5', '1', '2', '4', '8'].map((r) => el('option', { value: r, selected: r === '1' }, `${r}×`)));
  const plotCanvas = el('canvas', { class: 'plot', id: 'speed-plot' });
  const plot = new LinePlot(plotCanvas, { xLabel: 'time (s)', yLabel: 'tip speed (mm/s)', series: [{ x: series.t, y: series.speed, color: '#3fb6ff' }] });
  const thumbs = pathThumbnails(ctx, series);
  const when = m.started || m.created;

  app.append(el('section', { class: 'section' },
    el('div', { class: 'section-head' },
      el('div', {}, el('a', { href: '#/sessions', class: 'muted small' }, '← all sessions'),
        el('h2', { id: 'review-title' }, `${session.trainee || 'Trainee'} · ${session.task || 'session'}`),
        el('div', { class: 'muted' }, `${when ? fmtTime(when) : ''}${session.mode ? ` · ${session.mode} mode` : ''} · ${n} samples · ${stateOf(session)}${session.instructor ? ` · instructor ${session.instructor}` : ''}`),
        setupLine(session)),
      el('div', { class: 'row' },
        el('button', { class: 'btn', id: 'download-csv', onclick: () => download(`/api/sessions/${encodeURIComponent(id)}/path?format=csv`, `session-${id}.csv`) }, '↓ CSV'),
        el('button', { class: 'btn', id: 'download-json', onclick: () => download(`/api/sessions/${encodeURIComponent(id)}/path`, `session-${id}.json`) }, '↓ JSON'),
        el('button', { class: 'btn', id: 'compare-with', onclick: () => compareWith(ctx, session) }, 'Compare with…'))),
    metricTiles(m),
    el('div', { class: 'review-grid' },
      el('div', { class: 'card' }, el('h3', {}, 'Replay'), panel.root,
        el('div', { class: 'timeline' }, play, scrub, timeLabel, rate)),
      el('div', { class: 'review-side' },
        el('div', { class: 'card' }, el('h3', {}, 'Tip speed over time'), plotCanvas,
          el('p', { class: 'muted small' }, 'Click or drag on the plot to jump there.')),
        carmCard(session),
        el('div', { class: 'card' }, el('h3', {}, 'Path in each view'), thumbs.grid)))));

  let tNow = 0, playing = false, last = 0, raf = 0;
  const show = (t) => {
    tNow = Math.max(0, Math.min(tEnd, t));
    const i = indexAt(series.t, tNow);
    scrub.value = String(tNow);
    timeLabel.textContent = `${tNow.toFixed(1)} / ${tEnd.toFixed(1)} s`;
    app.querySelector('#replay-time').dataset.t = tNow.toFixed(3);
    plot.setCursor(tNow);
    if (i < 0) { panel.fluoro.setPose(null); return; }
    const row = series.rows[i];
    trail.points = series.tip.slice(0, i + 1);
    panel.fluoro.setPose({ visible: true, tip: series.tip[i], rotation: row.rotation, t_us: row.t_us });
    for (const f of thumbs.views) { f.extraMarks = [{ x: series.tip[i], color: '#ffb020', radius: 14 }]; f.requestDraw(); }
  };
  const frame = (now) => {
    if (!playing) return;
    const dt = (now - last) / 1000;
    last = now;
    show(tNow + dt * Number(rate.value));
    if (tNow >= tEnd) { setPlaying(false); return; }
    raf = requestAnimationFrame(frame);
  };
  const setPlaying = (p) => {
    playing = p && n > 1;
    play.textContent = playing ? '❚❚ Pause' : '▶ Play';
    play.dataset.playing = String(playing);
    if (playing) {
      if (tNow >= tEnd) show(0);
      last = performance.now();
      raf = requestAnimationFrame(frame);
    } else cancelAnimationFrame(raf);
  };
  play.addEventListener('click', () => setPlaying(!playing));
  scrub.addEventListener('input', () => { setPlaying(false); show(Number(scrub.value)); });
  plot.onSeek = (t) => { setPlaying(false); show(t); };
  const onKey = (e) => {
    if (e.target && /INPUT|TEXTAREA|SELECT|BUTTON/.test(e.target.tagName) && e.target !== scrub) return;
    if (e.key === ' ') { e.preventDefault(); setPlaying(!playing); }
    else if (e.key === 'ArrowRight') { setPlaying(false); show(tNow + 1); }
    else if (e.key === 'ArrowLeft') { setPlaying(false); show(tNow - 1); }
  };
  document.addEventListener('keydown', onKey);
  ctx.cleanup.push(() => { cancelAnimationFrame(raf); document.removeEventListener('keydown', onKey); });
  if (!n) app.querySelector('.timeline').append(el('span', { class: 'muted' }, 'This session has no recorded samples (was the tool visible while it ran?).'));
  show(0);
}

// The set-up the session was recorded with (calibration card, registration).
function setupLine(session) {
  const parts = [];
  const cal = session.calibration;
  const cams = Array.isArray(cal?.cameras) ? cal.cameras : Array.isArray(cal) ? cal : [];
  if (cams.length) parts.push(`calibration ${cams.map((c) => `${c.name} ${fmtNumber(c.rms_px, 2)} px`).join(', ')}`);
  const reg = session.registration;
  if (reg && Number.isFinite(Number(reg.fre_mm))) parts.push(`registration FRE ${fmtNumber(reg.fre_mm, 2)} mm`);
  else if (session.calibration !== undefined || session.registration !== undefined) parts.push(reg ? 'registration recorded' : 'no registration');
  return parts.length ? el('div', { class: 'muted small', id: 'review-setup' }, `Set-up: ${parts.join(' · ')}`) : null;
}

async function compareWith(ctx, session) {
  try {
    const all = await listSessions();
    const same = all.filter((s) => s.trainee === session.trainee && String(s.id) !== String(session.id));
    if (!same.length) { toast(`No other session of ${session.trainee} to compare with yet.`, 'info'); return; }
    const pickBox = el('div', { class: 'overlay', role: 'dialog' }, el('div', { class: 'overlay-box' },
      el('h2', {}, `Compare with another session of ${session.trainee}`),
      el('div', { class: 'pick-list' }, same.map((s) => {
        const m = metricsOf(s);
        return el('button', { class: 'btn pick', onclick: () => { pickBox.remove(); location.hash = `#/compare/${encodeURIComponent(session.id)}/${encodeURIComponent(s.id)}`; } },
          `${fmtTime(m.started || m.created)} · ${s.task || ''} · ${fmtDuration(m.duration)}`);
      })),
      el('button', { class: 'btn', onclick: () => pickBox.remove() }, 'Cancel')));
    document.body.append(pickBox);
  } catch (err) {
    toast(err.message, 'error');
  }
}

export async function renderCompare(app, ctx, idA, idB) {
  const [a, b] = await Promise.all([loadSession(idA), loadSession(idB)]);
  const ma = metricsOf(a.session), mb = metricsOf(b.session);
  const colors = ['rgba(0,190,255,0.95)', 'rgba(255,140,40,0.95)'];
  const rowsDef = [
    ['Duration', 'duration', (v) => fmtDuration(v), true],
    ['Path length', 'pathLength', (v) => fmtNumber(v, 0, 'mm'), true],
    ['Mean speed', 'meanSpeed', (v) => fmtNumber(v, 1, 'mm/s'), false],
    ['Peak speed', 'peakSpeed', (v) => fmtNumber(v, 0, 'mm/s'), false],
    ['Smoothness', 'smoothness', (v) => fmtNumber(v, 2), false],
    ['Shots', 'shots', (v) => fmtNumber(v, 0), true],
    ['Exposure', 'exposure', (v) => fmtNumber(v, 1, 's'), true],
    ['Tool visible', 'visible', (v) => fmtDuration(v), false],
  ];
  const label = (s, m, name) => el('span', {}, el('b', {}, name), el('br'), el('span', { class: 'muted small' }, `${fmtTime(m.started || m.created)} · ${s.task || ''}`));
  const table = el('table', { class: 'table compare-table', id: 'compare-table' },
    el('thead', {}, el('tr', {}, el('th', {}, ''), el('th', { class: 'num' }, el('span', { class: 'swatch', style: `background:${colors[0]}` }), label(a.session, ma, `Session ${a.session.id}`)),
      el('th', { class: 'num' }, el('span', { class: 'swatch', style: `background:${colors[1]}` }), label(b.session, mb, `Session ${b.session.id}`)), el('th', { class: 'num' }, 'change'))),
    el('tbody', {}, rowsDef.map(([name, key, fmt, lowerIsBetter]) => {
      const va = ma[key], vb = mb[key];
      let change = '–', cls = '';
      if (va !== null && vb !== null && va !== 0) {
        const pct = ((vb - va) / Math.abs(va)) * 100;
        change = `${pct >= 0 ? '+' : ''}${pct.toFixed(0)} %`;
        if (lowerIsBetter && Math.abs(pct) >= 1) cls = pct < 0 ? 'ok' : 'bad';
      }
      return el('tr', {}, el('td', {}, name), el('td', { class: 'num' }, fmt(va)), el('td', { class: 'num' }, fmt(vb)), el('td', { class: `num ${cls}` }, change));
    })));
  const panel = fluoroPanel(ctx, { id: 'compare-fluoro', keys: true });
  panel.fluoro.paths = [{ points: a.series.tip, color: colors[0], width: 3 }, { points: b.series.tip, color: colors[1], width: 3 }];
  const plotCanvas = el('canvas', { class: 'plot', id: 'compare-plot' });
  new LinePlot(plotCanvas, { xLabel: 'time (s)', yLabel: 'tip speed (mm/s)', series: [
    { x: a.series.t, y: a.series.speed, color: colors[0] }, { x: b.series.t, y: b.series.speed, color: colors[1] }] });
  app.append(el('section', { class: 'section' },
    el('div', { class: 'section-head' }, el('div', {}, el('a', { href: '#/sessions', class: 'muted small' }, '← all sessions'),
      el('h2', {}, `Compare: ${a.session.trainee || ''}`),
      a.session.trainee !== b.session.trainee ? el('div', { class: 'bad' }, 'These sessions belong to different trainees.') : null)),
    el('div', { class: 'review-grid' },
      el('div', { class: 'card' }, el('h3', {}, 'Paths'), panel.root),
      el('div', { class: 'review-side' }, el('div', { class: 'card' }, el('h3', {}, 'Metrics'), table),
        el('div', { class: 'card' }, el('h3', {}, 'Tip speed over time'), plotCanvas)))));
}
