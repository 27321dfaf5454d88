// The C-arm in the dashboard: the target views a new session asks for (each
// one of the presets, or typed angles), and the review's C-arm card (target views
// scored, time per angle band). Sessions API: docs/interfaces.md.

import { el, fmtNumber, fmtDuration } from './ui.js';
import { angleReadout } from './geometry.js';

// One target-view row: a preset or custom angles, and a tolerance.
function targetViewRow(views, n, onRemove) {
  const pick = el('select', { class: 'target-pick', name: 'target_view', 'aria-label': `Target view ${n}` },
    ...views.map((v) => el('option', { value: v.id }, `${v.label || v.id} (${angleReadout(v.angles)})`)),
    el('option', { value: 'custom' }, 'other angles…'));
  const orbital = el('input', { type: 'number', class: 'target-orbital', min: -90, max: 90, step: 1, value: 0, 'aria-label': `Target view ${n}: orbital angle, degrees (LAO positive)` });
  const angular = el('input', { type: 'number', class: 'target-angular', min: -45, max: 45, step: 1, value: 0, 'aria-label': `Target view ${n}: angular angle, degrees (cranial positive)` });
  const tolerance = el('input', { type: 'number', class: 'target-tolerance', min: 1, max: 45, step: 1, value: 5, 'aria-label': `Target view ${n}: tolerance, degrees` });
  const custom = el('span', { class: `target-custom${views.length ? ' hidden' : ''}` },
    el('label', {}, 'orbital °', orbital), el('label', {}, 'angular °', angular));
  pick.addEventListener('change', () => custom.classList.toggle('hidden', pick.value !== 'custom'));
  const remove = el('button', { type: 'button', class: 'btn btn-small target-remove', 'aria-label': `Remove target view ${n}` }, 'Remove');
  const title = el('span', { class: 'target-title' }, `Target ${n}`);
  const row = el('div', { class: 'row target-row' }, el('label', {}, title, pick), custom,
    el('label', {}, 'Tolerance °', tolerance), remove);
  remove.addEventListener('click', () => onRemove(row));
  // After a row above is removed the rest move up: labels follow the position.
  row.setNumber = (k) => {
    title.textContent = `Target ${k}`;
    pick.setAttribute('aria-label', `Target view ${k}`);
    orbital.setAttribute('aria-label', `Target view ${k}: orbital angle, degrees (LAO positive)`);
    angular.setAttribute('aria-label', `Target view ${k}: angular angle, degrees (cranial positive)`);
    tolerance.setAttribute('aria-label', `Target view ${k}: tolerance, degrees`);
    remove.setAttribute('aria-label', `Remove target view ${k}`);
  };
  row.value = () => {
    const tol = Number(tolerance.value) || 5;
    if (pick.value === 'custom' || !views.length) {
      const a = { orbital: Number(orbital.value) || 0, angular: Number(angular.value) || 0 };
      return { name: angleReadout(a), ...a, tolerance_deg: tol };
    }
    const v = views.find((x) => x.id === pick.value);
    return v ? { name: v.label || v.id, orbital: v.angles.orbital, angular: v.angles.angular, tolerance_deg: tol } : null;
  };
  row.focusFirst = () => pick.focus();
  return row;
}

/**
 * The "Target views" fields of the new-session form: rows added and removed
 * with buttons (keyboard reachable), each a preset or custom angles with a
 * tolerance. `value()` is the POST /api/sessions target_views (at most 16,
 * as the server takes).
 */
export function targetViewField(views) {
  const rows = el('div', { class: 'target-rows', id: 'target-rows' });
  const add = el('button', { type: 'button', class: 'btn btn-small', id: 'target-add' }, 'Add target view');
  const renumber = () => {
    [...rows.children].forEach((r, i) => r.setNumber(i + 1));
    add.disabled = rows.children.length >= 16;
  };
  const addRow = () => {
    const row = targetViewRow(views, rows.children.length + 1, (r) => {
      const next = r.nextElementSibling || r.previousElementSibling;
      r.remove();
      renumber();
      (next?.querySelector('select') || add).focus();
    });
    rows.append(row);
    renumber();
    return row;
  };
  add.addEventListener('click', () => addRow().focusFirst());
  const root = el('fieldset', { class: 'target-field', id: 'target-views' },
    el('legend', {}, 'Target views (optional)'), rows, add);
  const value = () => [...rows.children].map((r) => r.value()).filter(Boolean);
  return { root, value };
}

/** One line per target view: "true AP: 2.1° off after 3 shots ✓". */
export function targetViewLines(targets, { scored = true } = {}) {
  return (targets || []).map((t) => {
    const want = `${t.name} (${angleReadout(t)}, ±${fmtNumber(t.tolerance_deg, 0)}°)`;
    if (!scored) return el('li', { class: 'target-line' }, want);
    const result = t.error_deg === null || t.error_deg === undefined
      ? 'no shot with angles'
      : t.achieved
        ? `${fmtNumber(t.error_deg, 1)}° off at shot ${t.shots} ✓`
        : `missed: best ${fmtNumber(t.error_deg, 1)}° off in ${t.shots} shots`;
    return el('li', { class: `target-line ${t.achieved ? 'ok' : 'bad'}`, 'data-achieved': String(!!t.achieved) }, `${want}: ${result}`);
  });
}

/** The review's C-arm card, or null for a session without C-arm data (older ones). */
export function carmCard(session) {
  const m = session?.metrics || {};
  const bands = Array.isArray(m.time_per_angle_band) ? m.time_per_angle_band : [];
  const targets = Array.isArray(m.target_views) ? m.target_views : session?.target_views || [];
  if (!bands.length && !targets.length) return null;
  const half = (m.angle_band_deg || 15) / 2;
  const rows = [...bands].sort((a, b) => b.seconds - a.seconds).map((b) => el('tr', {},
    el('td', {}, `${angleReadout(b)}`), el('td', { class: 'muted small' }, `±${fmtNumber(half, 1)}°`),
    el('td', { class: 'num' }, fmtDuration(b.seconds)), el('td', { class: 'num' }, String(b.shots))));
  return el('div', { class: 'card', id: 'review-carm' },
    el('h3', {}, 'C-arm'),
    targets.length ? el('ul', { class: 'target-list', id: 'review-targets' }, targetViewLines(targets, { scored: Array.isArray(m.target_views) })) : null,
    bands.length ? el('table', { class: 'table', id: 'angle-bands' },
      el('thead', {}, el('tr', {}, el('th', {}, 'angle band'), el('th', {}, ''), el('th', { class: 'num' }, 'time'), el('th', { class: 'num' }, 'shots'))),
      el('tbody', {}, rows)) : null,
    el('p', { class: 'muted small' }, `${m.carm_positions ?? 0} C-arm positions, ${m.non_preset_shots ?? 0} shots off the presets.`));
}
