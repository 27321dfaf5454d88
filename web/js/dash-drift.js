// Dashboard drift watch (issue 13): a camera whose live reprojection residual
// of the tracked tool has grown past what its calibration allows (it was
// bumped) gets a warning on its Live-page card, with a "Re-solve this
// camera's pose" button. That runs the camera re-solve job
// (POST /api/calibration/solve {"kind":"camera"}) on live sightings of the
// tool, shows its progress and result card, and offers accept / discard.
// State: "drift" of each camera in GET /api/cameras and in the periodic
// {"type":"cameras"} message, and {"type":"drift"} / {"type":"calibration"}
// events on /ws/live (docs/interfaces.md).

import { api } from './api.js';
import { el, toast, fmtNumber } from './ui.js';
import { renderCard } from './dash-setup.js';

const enc = encodeURIComponent;
const RESOLVE_SECONDS = 10;

function warningText(name, d) {
  return `Camera ${name} has probably moved since calibration (bumped?): its live reprojection residual of the tool is ` +
    `${fmtNumber(d.live_rms_px, 1)} px, over the ${fmtNumber(d.threshold_px, 1)} px its calibration allows ` +
    `(${fmtNumber(d.calibration_rms_px, 2)} px when calibrated). Poses are less accurate until its pose is re-solved.`;
}

function resultLine(r) {
  if (!r) return null;
  return el('div', { class: 'small', 'data-k': 'resolve-result' },
    `reprojection ${fmtNumber(r.rms_before_px, 2)} → ${fmtNumber(r.rms_after_px, 2)} px · turned ${fmtNumber(r.rotation_change_deg, 2)}° · ` +
    `centre moved ${fmtNumber(r.centre_change_mm, 1)} mm · ${r.points} marker views in ${r.sightings} sightings`);
}

/**
 * Keeps the drift warnings of the Live page's camera cards. `cardOf(name)`
 * gives a camera's card element (or undefined). Returns {update(list), stop()}:
 * update with GET /api/cameras' list.
 */
export function watchDrift(ctx, cardOf) {
  const drift = new Map();   // camera -> its "drift" object
  const jobs = new Map();    // camera -> the re-solve job's JSON (this page's)
  const errors = new Map();  // camera -> the last request error
  let timer = null;

  const boxOf = (name) => {
    const card = cardOf(name);
    if (!card) return null;
    let box = card.querySelector('.drift-box');
    if (!box) {
      box = el('div', { class: 'drift-box hidden', role: 'status', 'aria-live': 'polite' });
      card.append(box);
    }
    return box;
  };

  const act = async (name, what, fn) => {
    errors.delete(name);
    try { await fn(); } catch (err) {
      if (err.status === 401) return;
      errors.set(name, `${what}: ${err.message}`);
      toast(`${what}: ${err.message}`, 'error');
    }
    render(name);
  };

  const follow = async () => {
    clearTimeout(timer);
    let running = false;
    for (const [name, job] of jobs) {
      if (job.state !== 'running') continue;
      try {
        jobs.set(name, await api(`/api/calibration/jobs/${enc(job.job)}`));
      } catch (err) {
        if (err.status === 404) jobs.delete(name);
      }
      running ||= jobs.get(name)?.state === 'running';
      render(name);
    }
    if (running) timer = setTimeout(follow, 1000);
  };

  const resolve = (name) => act(name, `Could not re-solve ${name}`, async () => {
    const answer = await api('/api/calibration/solve', { method: 'POST', body: { kind: 'camera', camera: name, seconds: RESOLVE_SECONDS } });
    jobs.set(name, { job: answer.job, kind: 'camera', state: 'running', progress: [] });
    render(name);
    follow();
  });
  const cancel = (name) => act(name, 'Could not cancel', async () => {
    await api(`/api/calibration/jobs/${enc(jobs.get(name).job)}/cancel`, { method: 'POST' });
    await follow();
  });
  const accept = (name) => act(name, 'Could not accept', async () => {
    const answer = await api(`/api/calibration/jobs/${enc(jobs.get(name).job)}/accept`, { method: 'POST' });
    jobs.delete(name);
    toast(`Camera ${name}: re-solved pose in force (${answer?.entry?.id || 'accepted'}); roll back in Set-up if needed`, 'ok');
  });
  const discard = (name) => { jobs.delete(name); errors.delete(name); render(name); };

  const buttons = (name, job) => {
    const b = (label, action, fn) => el('button', { class: 'btn', type: 'button', 'data-action': action, onclick: () => fn(name) }, label);
    if (job?.state === 'running') return [b('Cancel', 'cancel-resolve', cancel)];
    if (job?.state === 'done') return [b('Accept', 'accept-resolve', accept), b('Discard', 'discard-resolve', discard)];
    const again = job ? 'Try again' : 'Re-solve this camera\'s pose';
    return [b(again, 'resolve', resolve), job ? b('Close', 'discard-resolve', discard) : null];
  };

  function render(name) {
    const box = boxOf(name);
    if (!box) return;
    const d = drift.get(name);
    const job = jobs.get(name);
    const show = !!(d?.drifting || job);
    box.classList.toggle('hidden', !show);
    box.dataset.drifting = d?.drifting ? 'true' : 'false';
    box.dataset.job = job?.state || 'none';
    if (!show) { box.replaceChildren(); return; }
    const focused = box.contains(document.activeElement) ? document.activeElement.dataset.action : null;
    const lines = Array.isArray(job?.progress) ? job.progress.slice(-2) : [];
    // (replaceChildren would write a null as the text "null".)
    box.replaceChildren(...[
      el('div', { class: 'card-head' }, el('strong', { class: d?.drifting ? 'warn' : 'ok' }, d?.drifting ? 'Camera moved?' : 'Camera pose'),
        el('span', { class: `badge ${d?.drifting ? 'warn' : 'ok'}`, 'data-k': 'drift' },
          d ? `${fmtNumber(d.live_rms_px, 1)} / ${fmtNumber(d.threshold_px, 1)} px` : '–')),
      d?.drifting ? el('p', { class: 'small', 'data-k': 'drift-text' }, warningText(name, d)) : null,
      job?.state === 'running' ? el('p', { class: 'small muted', 'data-k': 'resolve-progress' },
        lines.length ? lines.join(' · ') : 'starting…', el('br'),
        'Wave the tool slowly through the volume, in view of this camera and the others (with 2 cameras: all its markers in view of the other).') : null,
      job?.state === 'failed' || job?.state === 'cancelled' ? el('p', { class: 'small bad', 'data-k': 'resolve-error' }, job.error || job.state) : null,
      job?.state === 'done' ? resultLine(job.result) : null,
      job?.state === 'done' && job.card ? renderCard(job.card) : null,
      errors.get(name) ? el('p', { class: 'small bad' }, errors.get(name)) : null,
      el('div', { class: 'row' }, buttons(name, job)),
    ].filter(Boolean));
    // Re-rendering must not lose the keyboard focus.
    if (focused) (box.querySelector(`[data-action="${focused}"]`) || box.querySelector('button'))?.focus();
  }

  const onDrift = (e) => {
    const m = e.detail;
    drift.set(m.camera, m);
    if (m.drifting) toast(`Camera ${m.camera} has moved? Live residual ${fmtNumber(m.live_rms_px, 1)} px over ${fmtNumber(m.threshold_px, 1)} px`, 'error');
    render(m.camera);
  };
  const onCalibration = (e) => {
    const m = e.detail;
    if (m.event !== 'job' || m.kind !== 'camera') return;
    const mine = [...jobs.entries()].find(([, j]) => j.job === m.job);
    if (!mine) return;
    jobs.set(mine[0], m);
    render(mine[0]);
  };
  ctx.live.addEventListener('drift', onDrift);
  ctx.live.addEventListener('calibration', onCalibration);

  return {
    update(list) {
      for (const c of list) {
        if (c.drift) drift.set(c.name, c.drift);
        else drift.delete(c.name);
        render(c.name);
      }
    },
    stop() {
      clearTimeout(timer);
      ctx.live.removeEventListener('drift', onDrift);
      ctx.live.removeEventListener('calibration', onCalibration);
    },
  };
}
