// Dashboard "People" page (#/people): trainees renamed or merged by any
// instructor, and, for an admin only, the instructor accounts (add, reset a
// password, remove). Everything is a button or a form field: keyboard
// reachable with Tab, Enter submits (docs/ui.md).

import { api } from './api.js';
import { el, toast, fmtTime } from './ui.js';

/** GET /api/me, or null on a server without it (the Users panel stays hidden). */
async function whoAmI() {
  try {
    return await api('/api/me');
  } catch (err) {
    if (err.status === 404) return null;
    throw err;
  }
}

// A button that asks once more ("Confirm ...") before it acts, for what
// cannot be undone; without a modal dialog, so the keyboard stays on it.
function confirmButton(label, confirmLabel, action, attrs = {}) {
  let armed = null;
  const button = el('button', { class: 'btn btn-small', type: 'button', ...attrs }, label);
  button.addEventListener('click', async () => {
    if (!armed) {
      button.textContent = confirmLabel;
      button.classList.add('btn-danger');
      armed = setTimeout(() => { armed = null; button.textContent = label; button.classList.remove('btn-danger'); }, 6000);
      return;
    }
    clearTimeout(armed);
    armed = null;
    button.disabled = true;
    try { await action(); } finally { button.disabled = false; }
  });
  return button;
}

// An inline one-field form (rename, new password): Enter or the button submits.
function inlineForm({ type = 'text', label, placeholder, submit, onsubmit, id }) {
  const input = el('input', { type, 'aria-label': label, placeholder, required: true, id });
  const form = el('form', { class: 'row inline-form' }, input, el('button', { class: 'btn btn-small', type: 'submit' }, submit));
  form.addEventListener('submit', async (e) => {
    e.preventDefault();
    await onsubmit(input.value, input);
  });
  return form;
}

async function act(what, fn, redraw) {
  try {
    await fn();
    toast(what, 'ok');
    await redraw();
  } catch (err) {
    toast(err.message, 'error');
  }
}

function userRow(user, me, redraw) {
  const reset = inlineForm({
    type: 'password', label: `new password for ${user.name}`, placeholder: 'new password', submit: 'Set password',
    onsubmit: (password) => act(`Password of ${user.name} changed; their logins ended`,
      () => api(`/api/users/${user.id}/password`, { method: 'POST', body: { password } }), redraw),
  });
  const remove = confirmButton('Remove', `Confirm: remove ${user.name}`,
    () => act(`${user.name} removed (their sessions are kept)`, () => api(`/api/users/${user.id}`, { method: 'DELETE' }), redraw),
    { 'data-action': 'remove', 'aria-label': `remove ${user.name}` });
  return el('tr', { 'data-user': user.name },
    el('td', {}, user.name, user.id === me.id ? el('span', { class: 'muted' }, ' (you)') : ''),
    el('td', {}, user.admin ? el('span', { class: 'badge ok' }, 'admin') : el('span', { class: 'muted' }, 'instructor')),
    el('td', {}, fmtTime(user.created_us)),
    el('td', {}, reset),
    el('td', {}, remove));
}

function addUserForm(redraw) {
  const name = el('input', { type: 'text', id: 'new-user-name', 'aria-label': 'name of the new instructor', placeholder: 'name', required: true, autocomplete: 'off' });
  const password = el('input', { type: 'password', id: 'new-user-password', 'aria-label': 'their password', placeholder: 'password (8+ characters)', required: true, autocomplete: 'new-password' });
  const admin = el('input', { type: 'checkbox', id: 'new-user-admin' });
  const message = el('div', { class: 'form-message', id: 'new-user-message', role: 'alert' });
  const form = el('form', { class: 'row', id: 'user-form' }, name, password,
    el('label', { class: 'row' }, admin, 'admin'),
    el('button', { class: 'btn btn-primary', type: 'submit', id: 'add-user' }, 'Add instructor'), message);
  form.addEventListener('submit', async (e) => {
    e.preventDefault();
    message.textContent = '';
    try {
      await api('/api/users', { method: 'POST', body: { name: name.value.trim(), password: password.value, admin: admin.checked } });
      toast(`Instructor ${name.value.trim()} added`, 'ok');
      // No password left in a field on a shared lab PC.
      form.reset();
      await redraw();
    } catch (err) {
      message.textContent = err.message;
    }
  });
  return form;
}

async function usersPanel(me) {
  const body = el('tbody');
  const panel = el('section', { class: 'section', id: 'users-panel', 'aria-label': 'Instructor accounts' },
    el('div', { class: 'section-head' }, el('h2', {}, 'Instructors'),
      el('span', { class: 'muted small' }, 'Admins manage the accounts; the last admin cannot be removed.')));
  const redraw = async () => {
    const { users } = await api('/api/users');
    body.replaceChildren(...users.map((u) => userRow(u, me, redraw)));
    panel.dataset.count = String(users.length);
  };
  panel.append(el('div', { class: 'card table-card' }, el('table', { class: 'table', id: 'users' },
    el('thead', {}, el('tr', {}, ['Name', 'Role', 'Since', 'Password', ''].map((h) => el('th', {}, h)))), body),
  addUserForm(redraw)));
  await redraw();
  return panel;
}

function traineeRow(trainee, all, redraw) {
  const rename = inlineForm({
    label: `new name for ${trainee.name}`, placeholder: 'new name', submit: 'Rename',
    onsubmit: (name) => act(`${trainee.name} is now ${name.trim()}`,
      () => api(`/api/trainees/${trainee.id}/rename`, { method: 'POST', body: { name: name.trim() } }), redraw),
  });
  const others = all.filter((t) => t.id !== trainee.id);
  const into = el('select', { 'aria-label': `merge ${trainee.name} into` },
    el('option', { value: '' }, 'merge into…'), ...others.map((t) => el('option', { value: String(t.id) }, t.name)));
  const merge = confirmButton('Merge', 'Confirm merge', async () => {
    if (!into.value) { toast('Pick the trainee to merge into first.', 'error'); return; }
    const target = others.find((t) => String(t.id) === into.value);
    await act(`${trainee.name}'s sessions now belong to ${target.name}`,
      () => api(`/api/trainees/${trainee.id}/merge`, { method: 'POST', body: { into: target.id } }), redraw);
  }, { 'aria-label': `merge ${trainee.name}` });
  return el('tr', { 'data-trainee': trainee.name },
    el('td', {}, trainee.name), el('td', { class: 'num' }, String(trainee.sessions)),
    el('td', {}, rename), el('td', {}, el('div', { class: 'row' }, into, merge)));
}

async function traineesPanel() {
  const body = el('tbody');
  const panel = el('section', { class: 'section', id: 'trainees-panel', 'aria-label': 'Trainees' },
    el('div', { class: 'section-head' }, el('h2', {}, 'Trainees'),
      el('span', { class: 'muted small' }, 'Merging moves every session of one trainee to the other; it cannot be undone.')));
  const redraw = async () => {
    const { trainees } = await api('/api/trainees');
    body.replaceChildren(...(trainees.length ? trainees.map((t) => traineeRow(t, trainees, redraw))
      : [el('tr', {}, el('td', { class: 'empty', colspan: 4 }, 'No trainees yet: they appear with their first session.'))]));
  };
  panel.append(el('div', { class: 'card table-card' }, el('table', { class: 'table', id: 'trainees' },
    el('thead', {}, el('tr', {}, ['Trainee', 'Sessions', 'Rename', 'Merge'].map((h) => el('th', {}, h)))), body)));
  await redraw();
  return panel;
}

export async function renderPeople(app, ctx) {
  const me = await whoAmI();
  ctx.user = me;
  app.append(await traineesPanel());
  // Only an admin sees the accounts; the server refuses the others anyway (403).
  if (me?.admin) app.append(await usersPanel(me));
}
