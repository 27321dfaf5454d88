// Dashboard "People" page against the real station-server: the first
// account (the harness's instructor) is the admin; it adds an instructor in
// the Users panel, that instructor logs in and sees no Users panel (and the
// server refuses them /api/users), the admin removes them again; a trainee
// is renamed and merged into another in the Trainees panel.

import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { Station, INSTRUCTOR, launchBrowser, screenshot, waitFor } from './harness.mjs';

const SECOND = { user: 'e2e-second', password: 'femur-patella-tibia-9' };
let station, browser, page;

before(async () => {
  station = await new Station('people').start({ agents: false });
  assert.ok(station.userAdded, '`station-server user add` failed (see artifacts/people-user-add.log)');
  browser = await launchBrowser({ width: 1600, height: 1000 });
  page = browser.page;
});

after(async () => {
  if (browser) {
    assert.deepEqual(browser.errors, [], `page errors: ${browser.errors.join('; ')}`);
    await browser.close();
  }
  if (station) await station.stop();
});

async function logIn(who) {
  await page.goto(`${station.base}/dashboard#/people`);
  await page.waitForSelector('#login-form:not(.hidden) #login-user');
  await page.fill('#login-user', who.user);
  await page.fill('#login-password', who.password);
  await page.press('#login-password', 'Enter');
  await page.waitForSelector('#trainees-panel', { timeout: 15000 });
}

async function logOut() {
  await page.click('#logout');
  await page.waitForSelector('#login-form:not(.hidden) #login-user');
}

const token = () => page.evaluate(() => sessionStorage.getItem('station.token'));

test('the admin adds an instructor with the keyboard; that instructor sees no Users panel', async () => {
  await logIn(INSTRUCTOR);
  await page.waitForSelector('#users-panel tr[data-user="e2e-instructor"]');
  // Keyboard only: focus the name field, type, Tab to the password, Enter.
  await page.focus('#new-user-name');
  await page.keyboard.type(SECOND.user);
  await page.keyboard.press('Tab');
  await page.keyboard.type(SECOND.password);
  await page.keyboard.press('Enter');
  await page.waitForSelector(`#users-panel tr[data-user="${SECOND.user}"]`, { timeout: 15000 });
  await screenshot(page, 'people-admin');
  await logOut();

  await logIn(SECOND);
  // The page has drawn (trainees), and no accounts panel came with it.
  assert.equal(await page.$('#users-panel'), null, 'a non-admin sees the Users panel');
  const refused = await station.json('/api/users', { headers: { Authorization: `Bearer ${await token()}` } });
  assert.equal(refused.status, 403);
  await logOut();
});

test('the admin removes that instructor; the last admin cannot be removed', async () => {
  await logIn(INSTRUCTOR);
  const row = `#users-panel tr[data-user="${SECOND.user}"]`;
  await page.waitForSelector(row);
  await page.click(`${row} button[data-action="remove"]`);
  await page.click(`${row} button[data-action="remove"]`);  // confirm
  await page.waitForSelector(row, { state: 'detached', timeout: 15000 });
  const login = await station.json('/api/login', { method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(SECOND) });
  assert.equal(login.status, 401, 'a removed instructor can still log in');
  // Removing oneself, the only admin, is refused with the reason shown.
  const self = `#users-panel tr[data-user="${INSTRUCTOR.user}"] button[data-action="remove"]`;
  await page.click(self);
  await page.click(self);
  await waitFor(async () => /last admin/i.test(await page.textContent('body')), { what: 'the last-admin refusal' });
  assert.ok(await page.$(`#users-panel tr[data-user="${INSTRUCTOR.user}"]`));
});

test('a trainee is renamed and merged into another from the Trainees panel', async () => {
  const auth = { Authorization: `Bearer ${await token()}`, 'Content-Type': 'application/json' };
  for (const trainee of ['Bob S', 'Bob Smith']) {
    const r = await station.json('/api/sessions', { method: 'POST', headers: auth, body: JSON.stringify({ trainee }) });
    assert.equal(r.status, 201, JSON.stringify(r.body));
  }
  await page.goto(`${station.base}/dashboard#/live`);
  await page.goto(`${station.base}/dashboard#/people`);
  await page.waitForSelector('#trainees-panel tr[data-trainee="Bob S"]');
  await page.fill('#trainees-panel tr[data-trainee="Bob S"] input', 'Bob  S.');
  await page.press('#trainees-panel tr[data-trainee="Bob S"] input', 'Enter');
  const renamed = '#trainees-panel tr[data-trainee="Bob  S."]';
  await page.waitForSelector(renamed, { timeout: 15000 });
  await page.selectOption(`${renamed} select`, { label: 'Bob Smith' });
  const merge = `${renamed} button[aria-label="merge Bob  S."]`;
  await page.click(merge);
  await page.click(merge);  // confirm
  await page.waitForSelector(renamed, { state: 'detached', timeout: 15000 });
  assert.equal((await page.textContent('#trainees-panel tr[data-trainee="Bob Smith"] td.num')).trim(), '2');
  const sessions = await station.json('/api/sessions', { headers: auth });
  assert.deepEqual(sessions.body.map((s) => s.trainee), ['Bob Smith', 'Bob Smith']);
});
