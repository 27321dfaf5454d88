// Small UI helpers shared by the pages: element builder, number formats,
// toasts (feedback for every action) and the `?` shortcut overlay.

export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === undefined || v === null || v === false) continue;
    if (k === 'class') node.className = v;
    else if (k === 'dataset') Object.assign(node.dataset, v);
    else if (k.startsWith('on') && typeof v === 'function') node.addEventListener(k.slice(2), v);
    else if (k === 'text') node.textContent = v;
    // Through the CSSOM: the server's CSP refuses inline style attributes.
    else if (k === 'style') node.style.cssText = v;
    else node.setAttribute(k, v === true ? '' : v);
  }
  for (const c of children.flat(Infinity)) {
    if (c === null || c === undefined || c === false) continue;
    node.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return node;
}

export const $ = (sel, root = document) => root.querySelector(sel);

/** "1:05.3" style from seconds. */
export function fmtDuration(seconds) {
  if (!Number.isFinite(seconds)) return '–';
  const s = Math.max(0, seconds);
  const m = Math.floor(s / 60);
  const rest = s - 60 * m;
  return m > 0 ? `${m}:${rest.toFixed(1).padStart(4, '0')}` : `${rest.toFixed(1)} s`;
}

export function fmtNumber(x, digits = 1, unit = '') {
  if (x === null || x === undefined || !Number.isFinite(Number(x))) return '–';
  return `${Number(x).toFixed(digits)}${unit ? ' ' + unit : ''}`;
}

export function fmtTime(t_us) {
  if (!t_us) return '–';
  const d = new Date(Number(t_us) / 1000);
  return d.toLocaleString([], { year: 'numeric', month: 'short', day: 'numeric', hour: '2-digit', minute: '2-digit' });
}

let toastBox = null;
/** A short message at the bottom right; kind: 'ok' | 'error' | 'info'. */
export function toast(message, kind = 'info', ms = kind === 'error' ? 8000 : 3500) {
  if (!toastBox) {
    toastBox = el('div', { class: 'toasts', role: 'status', 'aria-live': 'polite' });
    document.body.append(toastBox);
  }
  const t = el('div', { class: `toast toast-${kind}` }, message);
  toastBox.append(t);
  while (toastBox.children.length > 3) toastBox.firstChild.remove();
  setTimeout(() => t.remove(), ms);
  return t;
}

/** The `?` overlay listing keyboard shortcuts: [[keys, what], ...]. */
export function installShortcutHelp(shortcuts) {
  const list = el('dl', { class: 'shortcut-list' },
    shortcuts.map(([k, what]) => [el('dt', {}, ...k.split(' ').map((x) => el('kbd', {}, x))), el('dd', {}, what)]));
  const overlay = el('div', { class: 'overlay hidden', id: 'shortcuts', role: 'dialog', 'aria-label': 'Keyboard shortcuts' },
    el('div', { class: 'overlay-box' },
      el('h2', {}, 'Keyboard shortcuts'),
      list,
      el('p', { class: 'muted' }, 'Press ? or Esc to close.')));
  overlay.addEventListener('click', (e) => { if (e.target === overlay) overlay.classList.add('hidden'); });
  document.body.append(overlay);
  const toggle = (show = overlay.classList.contains('hidden')) => overlay.classList.toggle('hidden', !show);
  document.addEventListener('keydown', (e) => {
    if (isTyping(e)) return;
    if (e.key === '?') { toggle(); e.preventDefault(); }
    else if (e.key === 'Escape') toggle(false);
  });
  return toggle;
}

export function isTyping(e) {
  const t = e.target;
  return t && (t.tagName === 'INPUT' || t.tagName === 'TEXTAREA' || t.tagName === 'SELECT' || t.isContentEditable);
}
