// Pieces the dashboard pages share: a fluoro panel with view buttons and
// authenticated downloads.

import { FluoroView } from './fluoro.js';
import { angleReadout } from './geometry.js';
import { el, toast } from './ui.js';
import { api } from './api.js';

/**
 * A square fluoro canvas with the view buttons above it.
 * Returns {root, fluoro, select(i), index}. Number keys select views when keys=true.
 */
export function fluoroPanel(ctx, { id = 'fluoro', keys = false, size = 'large' } = {}) {
  const canvas = el('canvas', { id, class: 'fluoro-canvas', width: 512, height: 512 });
  const fluoro = new FluoroView(canvas);
  const caption = el('div', { class: 'fluoro-caption' });
  const buttons = el('div', { class: 'view-tabs' });
  const wrap = el('div', { class: `fluoro-wrap fluoro-${size}` }, canvas, caption);
  const root = el('div', { class: 'fluoro-panel' }, buttons, wrap);
  const panel = { root, fluoro, index: 0, onchange: null };
  if (!ctx.views.length) {
    buttons.append(el('span', { class: 'muted small' }, 'No C-arm views on this server (no CT loaded); the path is drawn on a blank screen.'));
  }
  ctx.views.forEach((v, i) => buttons.append(el('button', {
    class: 'btn btn-small view-tab', 'data-view': v.id, title: `${v.label || v.id} (key ${i + 1})`, onclick: () => panel.select(i),
  }, `${i + 1} ${v.label || v.id}`)));
  panel.select = (i) => {
    if (!ctx.views.length) return;
    panel.index = Math.max(0, Math.min(ctx.views.length - 1, i));
    const v = ctx.views[panel.index];
    for (const b of buttons.querySelectorAll('.view-tab')) b.classList.toggle('active', b.dataset.view === v.id);
    caption.textContent = `${v.label || v.id} · ${angleReadout(v.angles)}`;
    fluoro.setView(v);
    panel.onchange?.(v);
  };
  panel.select(0);
  if (keys) {
    const onKey = (e) => {
      const t = e.target;
      if (t && /INPUT|TEXTAREA|SELECT/.test(t.tagName)) return;
      if (/^[1-9]$/.test(e.key) && !e.ctrlKey && !e.metaKey && !e.altKey) panel.select(Number(e.key) - 1);
    };
    document.addEventListener('keydown', onKey);
    ctx.cleanup.push(() => document.removeEventListener('keydown', onKey));
  }
  return panel;
}

/** Downloads an authenticated endpoint as a file (an <a download> cannot send the bearer token). */
export async function download(path, filename) {
  try {
    const res = await api(path, { raw: true });
    const blob = await res.blob();
    const url = URL.createObjectURL(blob);
    const a = el('a', { href: url, download: filename });
    document.body.append(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(url), 10000);
    toast(`Downloaded ${filename}`, 'ok');
  } catch (err) {
    toast(`Download failed: ${err.message}`, 'error');
  }
}

/** A metric tile: label over a big value. */
export function tile(label, value, { id, hint } = {}) {
  return el('div', { class: 'tile', id, title: hint }, el('div', { class: 'tile-label' }, label), el('div', { class: 'tile-value' }, value));
}
