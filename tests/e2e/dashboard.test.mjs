// Instructor dashboard against the real station-server with two simulated
// agents: log in, camera cards, start a session for a trainee, stop it, find
// its metrics in the table, open the review (plots, path per view), replay
// it, download its CSV, and the 401 path back to the login form.

import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import fs from 'node:fs';
import path from 'node:path';
import { Station, INSTRUCTOR, launchBrowser, screenshot, waitFor, sleep, artifactsDir } from './harness.mjs';

const TRAINEE = 'Dr Zoë O\'Brien-Łukasz';
let station, browser, page, sessionId = null, sessionsProblem = null;

before(async () => {
  station = await new Station('dashboard').start();
  await station.waitForVisiblePoses();
  const login = await station.json('/api/login', { method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(INSTRUCTOR) });
  if (login.status === 404) sessionsProblem = 'POST /api/login is not on this server (sessions issue not merged)';
  else if (!station.userAdded) sessionsProblem = '`station-server user add` failed (see artifacts/dashboard-user-add.log)';
  browser = await launchBrowser({ width: 1920, height: 1080 });
  page = browser.page;
});

after(async () => {
  if (browser) {
    assert.deepEqual(browser.errors, [], `page errors: ${browser.errors.join('; ')}`);
    await browser.close();
  }
  if (station) await station.stop();
});

test('login: a wrong password is refused with a message, the right one opens the dashboard', async (t) => {
  await page.goto(`${station.base}/dashboard`);
  await page.waitForSelector('#login-form');
  if (sessionsProblem) return t.skip(sessionsProblem);
  await page.fill('#login-user', INSTRUCTOR.user);
  await page.fill('#login-password', 'wrong password');
  await page.click('#login-submit');
  await waitFor(async () => /wrong user name or password|too many/i.test(await page.textContent('#login-message')), { what: 'login error message' });
  await page.fill('#login-password', INSTRUCTOR.password);
  await page.click('#login-submit');
  await page.waitForSelector('#session-form', { timeout: 10000 });
  assert.ok(await page.evaluate(() => !!sessionStorage.getItem('station.token')));
});

test('camera cards show both simulated cameras connected', async (t) => {
  if (sessionsProblem) return t.skip(sessionsProblem);
  await page.waitForSelector('.camera-card[data-camera="left"][data-state="ok"]', { timeout: 10000 });
  await page.waitForSelector('.camera-card[data-camera="right"][data-state="ok"]', { timeout: 10000 });
  const fps = Number(await page.textContent('.camera-card[data-camera="left"] [data-k="fps"]'));
  // Measured from capture times: never above the agents' 30 fps (a busy
  // machine may make them skip frames, never add any).
  assert.ok(fps > 0 && fps < 31, `left camera fps ${fps} (the agents run at 30)`);
  // The agents send previews (--preview-every 15): the cards show them.
  for (const camera of ['left', 'right']) {
    await page.waitForSelector(`.camera-card[data-camera="${camera}"] .preview img:not(.hidden)`, { timeout: 15000 });
  }
  const shown = await page.$eval('.camera-card[data-camera="left"] .preview img', (img) => img.complete && img.naturalWidth);
  assert.ok(shown > 0, 'the left preview image did not load');
  await screenshot(page, 'dashboard-live-idle');
});

test('start a session for a trainee, see the live path, stop it', async (t) => {
  if (sessionsProblem) return t.skip(sessionsProblem);
  await page.fill('#trainee', TRAINEE);
  await page.fill('#task', 'Free navigation');
  await page.selectOption('#mode', 'live');
  await page.click('#start-session');
  await page.waitForSelector('#session-control[data-state="running"]', { timeout: 10000 });
  sessionId = await page.getAttribute('#session-control', 'data-session-id');
  assert.ok(sessionId, 'no session id on the running session card');
  assert.equal(await page.textContent('#session-trainee'), TRAINEE);
  await sleep(3500);
  await screenshot(page, 'dashboard-live-recording');
  const listed = await station.json('/api/sessions', { headers: { Authorization: `Bearer ${await page.evaluate(() => sessionStorage.getItem('station.token'))}` } });
  assert.equal(listed.status, 200);
  await page.click('#stop-session');
  await page.waitForSelector('#session-control[data-state="idle"]', { timeout: 10000 });
  await screenshot(page, 'dashboard-session-stopped');
  await page.waitForSelector(`.toast[data-session-id="${sessionId}"]`, { timeout: 5000 });
});

test('the sessions table lists it with metrics and sorts', async (t) => {
  if (sessionsProblem || !sessionId) return t.skip(sessionsProblem || 'no session was recorded');
  await page.goto(`${station.base}/dashboard#/sessions`);
  const row = `tr[data-session-id="${sessionId}"]`;
  await page.waitForSelector(row, { timeout: 10000 });
  assert.equal(await page.textContent(`${row} td[data-col="trainee"]`), TRAINEE);
  const duration = await page.textContent(`${row} td[data-col="duration"]`);
  assert.notEqual(duration, '–', 'no duration in the table');
  const pathMm = Number(await page.textContent(`${row} td[data-col="pathLength"]`));
  assert.ok(pathMm > 0, `path length ${pathMm}`);
  await page.click('th[data-sort="duration"]');
  await page.waitForSelector('th[data-sort="duration"].asc');
  await page.click('th[data-sort="duration"]');
  await page.waitForSelector('th[data-sort="duration"].desc');
  await screenshot(page, 'dashboard-sessions');
});

test('review: metrics, speed plot, path in each view, replay, CSV download', async (t) => {
  if (sessionsProblem || !sessionId) return t.skip(sessionsProblem || 'no session was recorded');
  await page.click(`tr[data-session-id="${sessionId}"]`);
  await page.waitForSelector('#speed-plot', { timeout: 10000 });
  assert.notEqual(await page.textContent('#m-duration .tile-value'), '–');
  assert.notEqual(await page.textContent('#m-path .tile-value'), '–');
  const plotInk = await page.evaluate(() => {
    const c = document.querySelector('#speed-plot');
    const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
    let n = 0;
    for (let i = 0; i < d.length; i += 4) if (d[i + 2] > 200 && d[i] < 120) n++;   // the blue speed line
    return n;
  });
  assert.ok(plotInk > 50, `speed plot has ${plotInk} line pixels`);
  const thumbs = await page.$$eval('#path-views canvas.thumb', (cs) => cs.length);
  const views = await station.views();
  if (Array.isArray(views)) assert.equal(thumbs, views.length, 'one path view per C-arm view');

  // Replay: play advances the time and moves the tool.
  const tipBefore = await page.getAttribute('#replay-fluoro', 'data-tip-px');
  await page.click('#play');
  await sleep(1500);
  const tNow = Number(await page.getAttribute('#replay-time', 'data-t'));
  assert.ok(tNow > 0.5, `replay time only ${tNow} s after 1.5 s of play`);
  if (Array.isArray(views) && views.length) assert.notEqual(await page.getAttribute('#replay-fluoro', 'data-tip-px'), tipBefore, 'the replayed tool did not move');
  await page.click('#play');
  await page.fill('#scrub', '1');
  await page.dispatchEvent('#scrub', 'input');
  assert.equal(await page.getAttribute('#replay-time', 'data-t'), '1.000');
  await screenshot(page, 'dashboard-review');

  const [download] = await Promise.all([page.waitForEvent('download', { timeout: 10000 }), page.click('#download-csv')]);
  const file = path.join(artifactsDir, `session-${sessionId}.csv`);
  await download.saveAs(file);
  const lines = fs.readFileSync(file, 'utf8').trim().split(/\r?\n/);
  assert.match(lines[0], /t_us/, `CSV header: ${lines[0]}`);
  assert.ok(lines.length > 20, `CSV has ${lines.length} lines`);
});

test('an expired or bad token goes back to the login with a message', async (t) => {
  if (sessionsProblem) return t.skip(sessionsProblem);
  await page.evaluate(() => sessionStorage.setItem('station.token', 'not-a-valid-token'));
  await page.goto(`${station.base}/dashboard#/sessions`);
  await page.waitForSelector('#login:not(.hidden)', { timeout: 10000 });
  assert.match(await page.textContent('#login-message'), /log in again/i);
  await screenshot(page, 'dashboard-login-expired');
});
