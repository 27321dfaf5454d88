// Dashboard registration wizard: touch each fiducial bead of the phantom
// with the probe tip and capture it (POST /api/registration/fiducials/{id}),
// solve (POST /api/registration/solve), read FRE, each point's error and the
// predicted TRE, accept.

import { api, loadViews } from './api.js';
import { el, toast, fmtNumber } from './ui.js';

// The CT's fiducial list, the captures so far and the registration in force
// (GET /api/registration). `fiducials` is empty when the CT has none.
async function loadFiducials() {
  const r = await api('/api/registration');
  const list = Array.isArray(r?.fiducials) ? r.fiducials : [];
  return { fiducials: list.map((f) => ({ id: String(f.id), ct: f.ct || null, label: f.label || null, world: f.world || null })), current: r };
}

function inForceText(current) {
  if (!current) return 'CT to tracking world';
  if (current.source === 'default') return 'in force: default placement (not measured)';
  const from = current.source === 'file' ? 'from file' : 'solved';
  return `in force (${from}): FRE ${fmtNumber(current.fre_mm, 2)} mm${referenceNote(current.reference)}`;
}

// A reference tool on the phantom (GET /api/registration "reference"): the
// captures are taken relative to it, and the solve follows it.
function referenceNote(reference) {
  if (!reference || typeof reference !== 'object') return '';
  const name = `'${reference.tool}'`;
  if (reference.state === 'not_registered' && reference.pending) return ` · reference ${name} not seen yet: this registration is anchored to it when it is first seen`;
  if (reference.state === 'not_registered') return ` · reference ${name} not in this registration: capture and solve again`;
  if (reference.state === 'not_seen') return ` · relative to reference ${name} (not seen now: keep it in view)`;
  return ` · relative to reference ${name}`;
}

/**
 * Predicted TRE at a target r (Fitzpatrick, West & Maurer 1998, Eq. 46):
 * TRE^2(r) ~= FLE^2 / N (1 + 1/3 sum_k d_k^2 / f_k^2), with d_k the target's
 * distance from principal axis k of the fiducial configuration and f_k the
 * fiducials' RMS distance from that axis; FLE^2 ~= FRE^2 N / (N - 2) (Eq. 10).
 */
export function predictedTre(points, fre, target) {
  const N = points.length;
  if (N < 3 || !Number.isFinite(fre)) return null;
  const c = [0, 1, 2].map((k) => points.reduce((s, p) => s + p[k], 0) / N);
  const q = points.map((p) => [p[0] - c[0], p[1] - c[1], p[2] - c[2]]);
  // Covariance and its eigenvectors (Jacobi): principal axes of the fiducials.
  const A = [0, 1, 2].map((i) => [0, 1, 2].map((j) => q.reduce((s, p) => s + p[i] * p[j], 0)));
  const V = [[1, 0, 0], [0, 1, 0], [0, 0, 1]];
  for (let sweep = 0; sweep < 30; sweep++) {
    for (const [p, r] of [[0, 1], [0, 2], [1, 2]]) {
      if (Math.abs(A[p][r]) < 1e-12) continue;
      const theta = (A[r][r] - A[p][p]) / (2 * A[p][r]);
      const t = Math.sign(theta || 1) / (Math.abs(theta) + Math.sqrt(theta * theta + 1));
      const cs = 1 / Math.sqrt(t * t + 1), sn = t * cs;
      for (let k = 0; k < 3; k++) {
        const akp = A[k][p], akr = A[k][r];
        A[k][p] = cs * akp - sn * akr; A[k][r] = sn * akp + cs * akr;
      }
      for (let k = 0; k < 3; k++) {
        const apk = A[p][k], ark = A[r][k];
        A[p][k] = cs * apk - sn * ark; A[r][k] = sn * apk + cs * ark;
      }
      for (let k = 0; k < 3; k++) {
        const vkp = V[k][p], vkr = V[k][r];
        V[k][p] = cs * vkp - sn * vkr; V[k][r] = sn * vkp + cs * vkr;
      }
    }
  }
  const fle2 = (fre * fre * N) / Math.max(1, N - 2);
  const d = [target[0] - c[0], target[1] - c[1], target[2] - c[2]];
  let sum = 0;
  for (let k = 0; k < 3; k++) {
    const axis = [V[0][k], V[1][k], V[2][k]];
    const distToAxis2 = (v) => { const along = v[0] * axis[0] + v[1] * axis[1] + v[2] * axis[2]; return v[0] ** 2 + v[1] ** 2 + v[2] ** 2 - along * along; };
    const f2 = q.reduce((s, p) => s + distToAxis2(p), 0) / N;
    if (f2 > 1e-9) sum += distToAxis2(d) / f2;
  }
  return Math.sqrt((fle2 / N) * (1 + sum / 3));
}

// "Load markups from Slicer": a .mrk.json or .fcsv file becomes the CT's
// fiducial list (PUT /api/registration/fiducials, docs/slicer.md), then the
// wizard starts again with it.
function markupsUpload(app, ctx) {
  const input = el('input', { type: 'file', accept: '.json,.fcsv', id: 'reg-markups-file', class: 'hidden' });
  const button = el('button', { class: 'btn', id: 'reg-markups' }, 'Load fiducials from Slicer…');
  button.addEventListener('click', () => input.click());
  input.addEventListener('change', async () => {
    const file = input.files?.[0];
    if (!file) return;
    const name = file.name.toLowerCase();
    const format = name.endsWith('.fcsv') ? 'fcsv' : name.endsWith('.mrk.json') ? 'mrk.json' : null;
    if (!format) {
      toast('Choose a Slicer markups file (.mrk.json or .fcsv).', 'error');
      return;
    }
    try {
      const r = await api(`/api/registration/fiducials?format=${format}`, { method: 'PUT', textBody: await file.text() });
      toast(`Loaded ${r?.fiducials?.length ?? 0} fiducials from ${file.name}; capture them again.`, 'ok');
      app.replaceChildren();
      await renderRegistration(app, ctx);
    } catch (e) {
      toast(e.message, 'error');
    }
  });
  return el('span', {}, button, input);
}

export async function renderRegistration(app, ctx) {
  const { fiducials, current } = await loadFiducials();
  if (!fiducials.length) {
    app.append(el('section', { class: 'section' },
      el('div', { class: 'section-head' }, el('h2', {}, 'Registration'), el('div', { class: 'muted', id: 'reg-in-force' }, inForceText(current))),
      el('div', { class: 'card', id: 'reg-no-fiducials' },
        el('h3', {}, 'This CT has no fiducial list'),
        el('p', {}, 'Live registration needs the CT positions of the phantom\'s fiducial beads. Start the server with the phantom\'s CT and its list, e.g. ',
          el('code', {}, 'station-ct phantom -o phantom && station-server --ct phantom/dicom'), ' (the list ', el('code', {}, 'phantom/fiducials.json'), ' is found beside the CT), or give ', el('code', {}, '--fiducials FILE'), '.'),
        el('p', { class: 'muted' }, 'Without it the station places the CT at the cameras\' workspace centre.'),
        el('p', {}, 'Or place the beads on the CT in 3D Slicer and load the markups here: ', markupsUpload(app, ctx)))));
    return;
  }
  const captured = new Map();   // id -> world xyz
  for (const f of fiducials) if (Array.isArray(f.world)) captured.set(f.id, f.world);
  let selected = fiducials.find((f) => !captured.has(f.id))?.id ?? fiducials[0].id;
  let result = null;

  const tipBox = el('div', { class: 'tip-readout', id: 'reg-tip' }, '–');
  const list = el('div', { class: 'fiducial-list', id: 'fiducials' });
  const resultBox = el('div', { class: 'card', id: 'reg-result' });
  const solveBtn = el('button', { class: 'btn btn-primary btn-big', id: 'solve' }, 'Solve registration');
  const resetBtn = el('button', { class: 'btn', id: 'reset-reg' }, 'Start again');

  app.append(el('section', { class: 'section' },
    el('div', { class: 'section-head' }, el('h2', {}, 'Registration'),
      el('div', { class: 'muted', id: 'reg-in-force' }, inForceText(current))),
    el('ol', { class: 'steps' },
      el('li', {}, 'Touch a fiducial bead of the phantom with the probe tip and hold still.'),
      el('li', {}, 'Press ', el('b', {}, 'Capture'), ' (key C). Repeat for every bead (3 at least, all for the best result).'),
      el('li', {}, el('b', {}, 'Solve'), ', check FRE and each point\'s error, then ', el('b', {}, 'Accept'), '.')),
    el('div', { class: 'reg-grid' },
      el('div', { class: 'card' }, el('h3', {}, 'Probe tip'), tipBox, list, el('div', { class: 'row' }, solveBtn, resetBtn, markupsUpload(app, ctx))),
      resultBox)));

  const drawList = () => {
    list.replaceChildren(...fiducials.map((f) => {
      const done = captured.get(f.id);
      const err = result?.points?.find((p) => String(p.id) === f.id)?.error_mm;
      const btn = el('button', { class: `btn btn-small ${f.id === selected ? 'btn-primary' : ''}`, 'data-capture': f.id }, done ? 'Recapture' : 'Capture');
      btn.addEventListener('click', (e) => { e.stopPropagation(); selected = f.id; capture(f.id); });
      return el('div', { class: `fiducial ${f.id === selected ? 'selected' : ''} ${done ? 'done' : ''}`, 'data-fiducial': f.id, onclick: () => { selected = f.id; drawList(); } },
        el('span', { class: 'fid-id' }, f.label || `#${f.id}`),
        el('span', { class: 'muted small mono' }, f.ct ? `CT ${f.ct.map((x) => Number(x).toFixed(1)).join(', ')}` : ''),
        el('span', { class: 'mono small' }, done ? `✓ ${done.map((x) => Number(x).toFixed(1)).join(', ')}` : 'not captured'),
        err !== undefined ? el('span', { class: `mono small ${err > 2 ? 'bad' : 'ok'}` }, `${fmtNumber(err, 2)} mm`) : el('span', {}),
        btn);
    }));
    solveBtn.disabled = captured.size < 3;
    solveBtn.title = captured.size < 3 ? 'Capture at least 3 fiducials first' : '';
  };

  const capture = async (id) => {
    const pose = ctx.live.lastPose;
    if (!pose?.visible || performance.now() - ctx.live.lastPoseAt > 500) {
      toast('The probe is not seen by the cameras. Bring it into view, touch the bead, then capture again.', 'error');
      return;
    }
    try {
      const r = await api(`/api/registration/fiducials/${encodeURIComponent(id)}`, { method: 'POST', body: {} });
      const world = r?.world || r?.xyz || r?.tip || pose.tip;
      captured.set(id, world);
      toast(`Fiducial ${id} captured`, 'ok');
      const next = fiducials.find((f) => !captured.has(f.id));
      if (next) selected = next.id;
      drawList();
    } catch (err) {
      toast(`Capture of fiducial ${id} failed: ${err.message}`, 'error');
    }
  };

  const showResult = () => {
    resultBox.replaceChildren(el('h3', {}, 'Result'));
    if (!result) { resultBox.append(el('p', { class: 'muted' }, 'Solve to see the fiducial registration error (FRE) and each point\'s error.')); return; }
    const pts = result.points || [];
    const worlds = pts.map((p) => p.world).filter(Array.isArray);
    const tre = worlds.length >= 3 ? predictedTre(worlds, result.fre_mm, worlds.reduce((s, p) => s.map((x, k) => x + p[k] / worlds.length), [0, 0, 0])) : null;
    const treFar = worlds.length >= 3 ? Math.max(...worlds.map((w) => predictedTre(worlds, result.fre_mm, w))) : null;
    const maxErr = Math.max(1e-6, ...pts.map((p) => p.error_mm || 0));
    const good = result.fre_mm <= 1.0;
    resultBox.append(
      el('div', { class: 'tiles' },
        el('div', { class: 'tile' }, el('div', { class: 'tile-label' }, 'FRE'), el('div', { class: `tile-value ${good ? 'ok' : 'bad'}`, id: 'fre' }, fmtNumber(result.fre_mm, 2, 'mm'))),
        el('div', { class: 'tile' }, el('div', { class: 'tile-label' }, 'predicted TRE, centre'), el('div', { class: 'tile-value', id: 'tre' }, fmtNumber(tre, 2, 'mm'))),
        el('div', { class: 'tile' }, el('div', { class: 'tile-label' }, 'predicted TRE, edge'), el('div', { class: 'tile-value' }, fmtNumber(treFar, 2, 'mm')))),
      el('table', { class: 'table' }, el('thead', {}, el('tr', {}, el('th', {}, 'fiducial'), el('th', { class: 'num' }, 'error'), el('th', {}, ''))),
        el('tbody', {}, pts.map((p) => el('tr', {}, el('td', {}, `#${p.id}`), el('td', { class: 'num mono' }, fmtNumber(p.error_mm, 2, 'mm')),
          el('td', { class: 'bar-cell' }, el('div', { class: `bar ${p.error_mm > 2 ? 'bad' : ''}`, style: `width:${(100 * (p.error_mm || 0)) / maxErr}%` })))))),
      el('p', { class: good ? 'ok' : 'bad' }, good ? 'Good: FRE under 1 mm.' : 'FRE above 1 mm: recapture the points with the largest error (hold the probe still on the bead), then solve again.'),
      el('p', { class: 'muted small' }, 'The solve is in force already: the C-arm views and new sessions follow it. Recapture and solve again to replace it.'),
      el('div', { class: 'row' }, el('button', { class: 'btn btn-primary btn-big', id: 'accept', onclick: accept }, 'Accept')));
  };

  const accept = async () => {
    ctx.views = await loadViews().catch(() => ctx.views);
    toast(`Registration in force (FRE ${fmtNumber(result.fre_mm, 2)} mm). The C-arm views follow it.`, 'ok');
    location.hash = '#/live';
  };

  solveBtn.addEventListener('click', async () => {
    solveBtn.disabled = true;
    solveBtn.textContent = 'Solving…';
    try {
      result = await api('/api/registration/solve', { method: 'POST', body: {} });
      toast(`Solved: FRE ${fmtNumber(result?.fre_mm, 2)} mm`, 'ok');
      app.querySelector('#reg-in-force').textContent = inForceText({ ...result, source: 'solved' });
    } catch (err) {
      toast(`Solve failed: ${err.message}`, 'error');
    } finally {
      solveBtn.textContent = 'Solve registration';
      drawList();
      showResult();
    }
  });
  resetBtn.addEventListener('click', async () => {
    try {
      await api('/api/registration/fiducials', { method: 'DELETE' });
    } catch (err) {
      toast(`Could not clear the captures: ${err.message}`, 'error');
      return;
    }
    captured.clear(); result = null; selected = fiducials[0].id; drawList(); showResult();
    toast('Captures cleared. Capture each fiducial again.', 'info');
  });

  const onPose = (e) => {
    const p = e.detail;
    tipBox.textContent = p.visible ? `${p.tip.map((x) => x.toFixed(1)).join(', ')} mm   rms ${fmtNumber(p.rms_mm, 2)} mm` : 'tool not seen by cameras';
    tipBox.classList.toggle('bad', !p.visible);
  };
  ctx.live.addEventListener('pose', onPose);
  const onKey = (e) => {
    if (e.target && /INPUT|TEXTAREA|SELECT/.test(e.target.tagName)) return;
    if (e.key === 'c' || e.key === 'C') capture(selected);
  };
  document.addEventListener('keydown', onKey);
  ctx.cleanup.push(() => { ctx.live.removeEventListener('pose', onPose); document.removeEventListener('keydown', onKey); });
  drawList();
  showResult();
}
