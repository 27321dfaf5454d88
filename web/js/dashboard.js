// Instructor dashboard: login, then hash routes
//   #/live            cameras, session control, live view with the path traced
//   #/sessions        sortable table of recorded sessions
//   #/session/ID      review: replay on a timeline, speed plot, path per view, downloads
//   #/compare/A/B     two sessions of one trainee side by side
//   #/registration    fiducial registration wizard
//   #/setup/STEP      set-up: lenses, wand, world frame, tool, verification, history
//   #/people          trainees (rename, merge) and, for admins, instructor accounts

import { api, auth, setUnauthorizedHandler, loadViews } from './api.js';
import { LiveSocket } from './live.js';
import { loadTools } from './geometry.js';
import { $, el, toast, installShortcutHelp, isTyping } from './ui.js';
import { renderLive } from './dash-live.js';
import { renderSessions, renderReview, renderCompare } from './dash-sessions.js';
import { renderRegistration } from './dash-registration.js';
import { renderSetup } from './dash-setup.js';
import { renderPeople } from './dash-people.js';

export const ctx = {
  views: [],
  live: new LiveSocket(),
  cleanup: [],          // functions the current page registered to run when leaving it
  user: null,
};
ctx.live.authToken = () => auth.token;  // full session events for instructors
window.station = ctx;   // for tests and the console

// ---- login ----

function showLogin(message = '') {
  $('#app').classList.add('hidden');
  $('#login').classList.remove('hidden');
  $('#tabs').classList.add('hidden');
  $('.who').classList.add('hidden');
  const msg = $('#login-message');
  msg.textContent = message;
  msg.classList.toggle('hidden', !message);
  document.body.dataset.page = 'login';
  setTimeout(() => $('#login-user').focus(), 0);
}

function showApp() {
  $('#login').classList.add('hidden');
  $('#app').classList.remove('hidden');
  $('#tabs').classList.remove('hidden');
  $('.who').classList.remove('hidden');
  $('#who-name').textContent = auth.user || '';
}

setUnauthorizedHandler(() => {
  const had = !!auth.token;
  auth.clear();
  leavePage();
  showLogin(had ? 'Your login expired or was revoked. Log in again to continue.' : 'Log in to continue.');
});

$('#login-form').addEventListener('submit', async (e) => {
  e.preventDefault();
  const user = $('#login-user').value.trim();
  const password = $('#login-password').value;
  const button = $('#login-submit');
  const msg = $('#login-message');
  button.disabled = true;
  button.textContent = 'Logging in…';
  try {
    const answer = await api('/api/login', { method: 'POST', body: { user, password }, auth: false });
    if (!answer?.token) throw new Error('The server answered without a token. Check the server version.');
    auth.set(answer.token, user);
    ctx.live.authenticate();
    $('#login-password').value = '';
    msg.textContent = '';
    showApp();
    toast(`Logged in as ${user}`, 'ok');
    route();
  } catch (err) {
    msg.classList.remove('hidden');
    msg.textContent = err.status === 401 || err.status === 403
      ? 'Wrong user name or password. Check both and try again.'
      : err.message;
  } finally {
    button.disabled = false;
    button.textContent = 'Log in';
  }
});

$('#logout').addEventListener('click', () => {
  // The server revokes the token (a shared lab PC); forgotten here either way.
  api('/api/logout', { method: 'POST' }).catch(() => {});
  auth.clear();
  leavePage();
  showLogin('Logged out.');
});

// ---- router ----

function leavePage() {
  for (const fn of ctx.cleanup.splice(0)) {
    try { fn(); } catch { /* a page's cleanup must not break navigation */ }
  }
}

async function route() {
  if (!auth.token) {
    showLogin();
    return;
  }
  showApp();
  leavePage();
  const hash = location.hash || '#/live';
  const parts = hash.replace(/^#\/?/, '').split('/').map(decodeURIComponent);
  const app = $('#app');
  app.replaceChildren();
  const tab = { live: 'live', sessions: 'sessions', session: 'sessions', compare: 'sessions', registration: 'registration', setup: 'setup', people: 'people' }[parts[0]] || 'live';
  for (const a of document.querySelectorAll('#tabs a')) a.classList.toggle('active', a.dataset.tab === tab);
  document.body.dataset.page = parts[0] || 'live';
  try {
    if (parts[0] === 'sessions') await renderSessions(app, ctx);
    else if (parts[0] === 'session' && parts[1]) await renderReview(app, ctx, parts[1]);
    else if (parts[0] === 'compare' && parts[1] && parts[2]) await renderCompare(app, ctx, parts[1], parts[2]);
    else if (parts[0] === 'registration') await renderRegistration(app, ctx);
    else if (parts[0] === 'setup') await renderSetup(app, ctx, parts[1]);
    else if (parts[0] === 'people') await renderPeople(app, ctx);
    else await renderLive(app, ctx);
  } catch (err) {
    if (err.status === 401) return;
    app.append(el('div', { class: 'card error-card' }, el('h2', {}, 'This page could not load'), el('p', {}, err.message),
      el('button', { class: 'btn', onclick: () => route() }, 'Try again')));
  }
}

window.addEventListener('hashchange', route);

// ---- connection dot, shortcuts ----

setInterval(() => {
  const c = $('#conn');
  c.textContent = ctx.live.connected ? 'live' : 'reconnecting…';
  c.className = `dot small ${ctx.live.connected ? 'dot-ok' : 'dot-bad'}`;
}, 500);

const toggleHelp = installShortcutHelp([
  ['L', 'live: cameras and session control'],
  ['S', 'sessions list'],
  ['R', 'registration wizard'],
  ['U', 'set-up: calibrate the cameras and the tool (← → between steps)'],
  ['P', 'people: trainees (rename, merge) and, for admins, instructor accounts'],
  ['N', 'live page: type a trainee name for a new session'],
  ['space', 'review: play / pause the replay'],
  ['← →', 'review: step 1 s back / forward'],
  ['1–9', 'select C-arm view (live and review)'],
  ['C', 'registration: capture the selected fiducial'],
  ['?', 'show this list'],
]);
$('#help').addEventListener('click', () => toggleHelp());
document.addEventListener('keydown', (e) => {
  if (isTyping(e) || e.ctrlKey || e.metaKey || e.altKey || !auth.token) return;
  const k = e.key.toLowerCase();
  if (k === 'l') location.hash = '#/live';
  else if (k === 's') location.hash = '#/sessions';
  else if (k === 'r') location.hash = '#/registration';
  else if (k === 'u') location.hash = '#/setup';
  else if (k === 'p') location.hash = '#/people';
});

// The server may still be rendering its views at start-up: retry, then redraw the page.
async function retryViews(delayMs = 2000) {
  await new Promise((r) => setTimeout(r, delayMs));
  try {
    ctx.views = await loadViews();
    if (ctx.views.length) { toast('C-arm views loaded', 'ok'); route(); }
  } catch {
    retryViews(Math.min(10000, delayMs * 2));
  }
}

// A registration solved here or on another dashboard moves the views' P.
ctx.live.addEventListener('registration', async () => {
  try {
    ctx.views = await loadViews();
    if ((location.hash || '#/live').startsWith('#/live')) route();
  } catch { /* kept until the next event */ }
});

// The tool's shape from the server (GET /api/tools; PROBE until it answers),
// again after a set-up step or a roll-back changed it, and on reconnection.
ctx.live.addEventListener('open', () => loadTools());
ctx.live.addEventListener('calibration', (e) => {
  if (e.detail.event === 'accepted' || e.detail.event === 'rolled_back') loadTools();
});

// ---- start ----

async function init() {
  ctx.live.start();
  await loadTools();
  try {
    ctx.views = await loadViews();
  } catch (err) {
    toast(`C-arm views not available yet (${err.message}); retrying in the background.`, 'error');
    retryViews();
  }
  await route();
  document.body.dataset.ready = 'true';
}
init();
