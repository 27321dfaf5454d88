// Colour tuning in a camera card (issue 14): the camera's preview with each
// marker class's mask drawn over it (computed here from the preview's
// pixels with the agent's HSV rule, web/js/colour.js), the H/S/V ranges as
// labelled number fields, "learn from the preview" (arm it for a marker,
// click that marker in the preview), and Apply (PUT
// /api/cameras/{name}/config), with the agent's acceptance or error shown.

import { api } from './api.js';
import { el } from './ui.js';
import { classColour, growBlob, hsvPlanes, labelPixels, rangeOf } from './colour.js';

const CHANNELS = [['h', 'H', 179], ['s', 'S', 255], ['v', 'V', 255]];
const PREVIEW_MS = 2000;

// The ranges the fields hold now, per marker of `config`.
function readFields(form, config) {
  return config.markers.map((m) => {
    const out = { id: m.id, name: m.name };
    for (const [c] of CHANNELS) {
      out[c] = ['min', 'max'].map((end) => Number(form.querySelector(`[data-id="${m.id}"][data-field="${c}_${end}"]`).value));
    }
    return out;
  });
}

function markerFieldset(camera, m, onLearn) {
  const fields = CHANNELS.flatMap(([c, label, max]) => ['min', 'max'].map((end, k) => {
    const id = `tune-${camera}-${m.id}-${c}-${end}`;
    return el('label', { class: 'tune-field', for: id }, `${label} ${end}`,
      el('input', { type: 'number', id, min: 0, max, step: 1, value: m[c][k], 'data-id': m.id, 'data-field': `${c}_${end}`, 'aria-label': `#${m.id} ${m.name} ${label} ${end}` }));
  }));
  const learn = el('button', { type: 'button', class: 'btn btn-small tune-learn', 'data-id': m.id, 'aria-pressed': 'false', title: 'then click this marker in the preview' }, 'Learn from preview');
  learn.addEventListener('click', () => onLearn(m.id, learn));
  return el('fieldset', { class: 'tune-marker', 'data-id': m.id },
    el('legend', {}, el('span', { class: 'swatch', 'data-swatch': m.id }), `#${m.id} ${m.name}`,
      el('span', { class: 'muted small tune-count', 'data-count': m.id }, '')),
    el('div', { class: 'tune-fields' }, fields), learn);
}

// "config: markers[1].s: ..." -> names the marker the index stands for.
function explainError(text, sent) {
  return String(text).replace(/markers\[(\d+)\](\.\w+)?/g, (all, i) => {
    const m = sent?.markers?.[Number(i)];
    return m ? `${all} (#${m.id} ${m.name || ''})`.replace(' )', ')') : all;
  });
}

/** Opens the tuner inside `card` for camera `camera`; returns {root, close()}. */
export function openColourTuner(card, camera) {
  const canvas = el('canvas', { class: 'tune-canvas', width: 480, height: 270, tabindex: '0', 'aria-label': `${camera} preview with the marker masks; after "Learn from preview", click a marker` });
  const showMasks = el('input', { type: 'checkbox', class: 'tune-show-masks', checked: true });
  const hint = el('div', { class: 'muted small tune-hint', role: 'status' }, 'Loading the agent\'s config…');
  const form = el('form', { class: 'tune-form', novalidate: true });
  const result = el('div', { class: 'tune-result', role: 'status', 'aria-live': 'polite' });
  const root = el('div', { class: 'colour-tuner', 'data-camera': camera },
    el('div', { class: 'tune-view' }, canvas,
      el('div', { class: 'tune-tools' }, el('label', {}, showMasks, 'show masks'), hint)),
    form, result);
  card.append(root);

  let config = null;       // {markers, max_per_id} as the agent reported it
  let planes = null;       // HSV planes of the image on the canvas
  let image = null;        // its ImageData
  let learning = null;     // {id, button} while armed

  const draw = () => {
    if (!image) return;
    const ctx = canvas.getContext('2d');
    if (!config || !showMasks.checked) { ctx.putImageData(image, 0, 0); return; }
    const markers = readFields(form, config);
    const labels = labelPixels(planes, markers);
    const colours = markers.map((m) => classColour(m).match(/\d+/g).map(Number)).map(([h, s, l]) => hslToRgb(h, s / 100, l / 100));
    const out = ctx.createImageData(image.width, image.height);
    const counts = new Array(markers.length).fill(0);
    for (let i = 0; i < labels.length; i += 1) {
      const k = labels[i];
      // Mask pixels in their class's colour, the rest dimmed so the masks stand out.
      const [r, g, b] = k ? colours[k - 1] : [image.data[4 * i] * 0.35, image.data[4 * i + 1] * 0.35, image.data[4 * i + 2] * 0.35];
      if (k) counts[k - 1] += 1;
      out.data.set([r, g, b, 255], 4 * i);
    }
    ctx.putImageData(out, 0, 0);
    markers.forEach((m, k) => {
      const n = form.querySelector(`[data-count="${m.id}"]`);
      if (n) n.textContent = ` · mask ${counts[k]} px`;
      const sw = form.querySelector(`[data-swatch="${m.id}"]`);
      if (sw) sw.style.background = classColour(m);
    });
    canvas.dataset.masks = JSON.stringify(Object.fromEntries(markers.map((m, k) => [m.id, counts[k]])));
  };

  // Previews are for instructors: GET /api/cameras (with the token) hands out
  // a short-lived signed URL an <img> can load.
  const previewUrl = async () => {
    try {
      const list = await api('/api/cameras');
      return list.find((c) => c.name === camera)?.preview_url || null;
    } catch { return null; }
  };
  const loadPreview = async () => {
    const url = await previewUrl();
    return url ? loadImage(url) : false;
  };
  const loadImage = (url) => new Promise((resolve) => {
    const img = new Image();
    img.onload = () => {
      canvas.width = img.naturalWidth;
      canvas.height = img.naturalHeight;
      const ctx = canvas.getContext('2d', { willReadFrequently: true });
      ctx.drawImage(img, 0, 0);
      image = ctx.getImageData(0, 0, canvas.width, canvas.height);
      planes = hsvPlanes(image.data, image.width, image.height);
      canvas.dataset.loaded = String(Date.now());
      draw();
      resolve(true);
    };
    img.onerror = () => resolve(false);
    img.src = url;
  });

  const onLearn = (id, button) => {
    for (const b of form.querySelectorAll('.tune-learn')) b.setAttribute('aria-pressed', 'false');
    if (learning?.id === id) { learning = null; hint.textContent = ''; return; }
    learning = { id, button };
    button.setAttribute('aria-pressed', 'true');
    const m = config.markers.find((x) => x.id === id);
    hint.textContent = `Click the ${m.name} marker (#${id}) in the preview.`;
    canvas.focus();
  };

  canvas.addEventListener('click', (e) => {
    if (!learning || !planes) return;
    const box = canvas.getBoundingClientRect();
    const x = ((e.clientX - box.left) / box.width) * canvas.width;
    const y = ((e.clientY - box.top) / box.height) * canvas.height;
    const range = rangeOf(planes, growBlob(planes, x, y));
    const m = config.markers.find((q) => q.id === learning.id);
    if (!range) { hint.textContent = `No coloured blob at that spot; click the middle of the ${m.name} marker.`; return; }
    for (const [c] of CHANNELS) {
      form.querySelector(`[data-id="${m.id}"][data-field="${c}_min"]`).value = range[c][0];
      form.querySelector(`[data-id="${m.id}"][data-field="${c}_max"]`).value = range[c][1];
    }
    learning.button.setAttribute('aria-pressed', 'false');
    learning = null;
    hint.textContent = `#${m.id} ${m.name} learnt from ${range.pixels} px: H ${range.h.join('–')}, S ${range.s.join('–')}, V ${range.v.join('–')}. Apply to use it.`;
    root.dataset.learnt = String(m.id);
    draw();
  });

  form.addEventListener('input', draw);
  showMasks.addEventListener('change', draw);
  form.addEventListener('submit', async (e) => {
    e.preventDefault();
    const apply = form.querySelector('.tune-apply');
    const body = { markers: readFields(form, config).map(({ id, h, s, v }) => ({ id, h, s, v })) };
    apply.disabled = true;
    result.className = 'tune-result';
    result.textContent = `Sending to ${camera}…`;
    try {
      const answer = await api(`/api/cameras/${encodeURIComponent(camera)}/config`, { method: 'PUT', body });
      config = answer.config;
      result.classList.add('ok');
      result.textContent = answer.persisted
        ? `Applied: ${camera} uses it now and saved it (kept after a restart).`
        : `Applied: ${camera} uses it now, but not saved (its agent runs without --config).`;
      root.dataset.applied = 'accepted';
    } catch (err) {
      const sent = { markers: body.markers.map((m) => ({ ...m, name: config.markers.find((x) => x.id === m.id)?.name })) };
      result.classList.add('bad');
      result.textContent = `Not applied: ${explainError(err.body?.error || err.message, sent)}`;
      root.dataset.applied = 'refused';
    } finally {
      apply.disabled = false;
    }
  });

  const timer = setInterval(() => { if (!learning) loadPreview(); }, PREVIEW_MS);
  (async () => {
    try {
      const answer = await api(`/api/cameras/${encodeURIComponent(camera)}/config`);
      config = answer.config;
      form.replaceChildren(...config.markers.map((m) => markerFieldset(camera, m, onLearn)),
        el('button', { type: 'submit', class: 'btn btn-primary tune-apply' }, `Apply to ${camera}`));
      hint.textContent = answer.persisted ? '' : 'This agent runs without --config: applied colours last until it restarts.';
      root.dataset.ready = 'true';
    } catch (err) {
      hint.textContent = `Cannot tune ${camera}: ${err.body?.error || err.message}`;
    }
    if (!(await loadPreview())) hint.textContent += ' No preview yet (start the agent with --preview-every N).';
  })();

  return { root, close: () => { clearInterval(timer); root.remove(); } };
}

/**
 * A "Tune colours" button in the card's head that opens and closes the
 * tuner under the card's status; returns a function closing it (page cleanup).
 */
export function addColourTuning(card, camera) {
  const button = el('button', { type: 'button', class: 'btn btn-small tune-toggle', 'aria-expanded': 'false' }, 'Tune colours');
  let tuner = null;
  const set = (next) => {
    tuner?.close();
    tuner = next;
    button.setAttribute('aria-expanded', String(!!tuner));
  };
  button.addEventListener('click', () => set(tuner ? null : openColourTuner(card, camera)));
  card.querySelector('.card-head').append(button);
  return () => set(null);
}

// CSS hsl() -> [r, g, b] 0..255.
function hslToRgb(h, s, l) {
  const a = s * Math.min(l, 1 - l);
  const f = (n) => {
    const k = (n + h / 30) % 12;
    return Math.round(255 * (l - a * Math.max(-1, Math.min(k - 3, 9 - k, 1))));
  };
  return [f(0), f(8), f(4)];
}
