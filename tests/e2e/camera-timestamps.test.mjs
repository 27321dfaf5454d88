// Issue 14: where a camera's frames carry no sensor timestamp, the
// dashboard says so. Two scripted agents against the real station-server:
// `left` says its capture times are the sensor's, `right` that they are its
// arrival times; GET /api/cameras reports each as `timestamp_source`, and
// each camera card on the Live page shows it, with a note for "arrival".

import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { Station, INSTRUCTOR, AGENT_TOKEN, launchBrowser, waitFor } from './harness.mjs';
import { startScriptedAgents } from './scripted-agent.mjs';

let station, agents, browser, page;

before(async () => {
  station = await new Station('camera-timestamps').start({ agents: false });
  agents = startScriptedAgents({ port: station.port, token: AGENT_TOKEN, calibrationPath: station.calibration, timestamps: { left: 'sensor', right: 'arrival' } });
  browser = await launchBrowser({ width: 1280, height: 800 });
  page = browser.page;
});

after(async () => {
  if (browser) {
    assert.deepEqual(browser.errors, [], `page errors: ${browser.errors.join('; ')}`);
    await browser.close();
  }
  agents?.stop();
  if (station) await station.stop();
});

test('GET /api/cameras names each camera\'s timestamp source', async () => {
  const cams = await waitFor(async () => {
    const r = await station.json('/api/cameras');
    return r.status === 200 && r.body.filter((c) => c.connected).length === 2 ? r.body : null;
  }, { what: 'both scripted agents connected' });
  assert.deepEqual(Object.fromEntries(cams.map((c) => [c.name, c.timestamp_source])), { left: 'sensor', right: 'arrival' });
});

test('the camera cards show the timestamp source, with a note where it is the arrival time', async () => {
  await page.goto(`${station.base}/dashboard`);
  await page.fill('#login-user', INSTRUCTOR.user);
  await page.fill('#login-password', INSTRUCTOR.password);
  await page.press('#login-password', 'Enter');
  const card = (name) => `.camera-card[data-camera="${name}"]`;
  await page.waitForSelector(`${card('left')}[data-timestamp-source="sensor"]`, { timeout: 15000 });
  await page.waitForSelector(`${card('right')}[data-timestamp-source="arrival"]`, { timeout: 15000 });
  assert.equal(await page.textContent(`${card('left')} [data-k="timestamps"]`), 'sensor');
  assert.equal(await page.isVisible(`${card('left')} [data-k="timestamps-note"]`), false);
  assert.equal(await page.textContent(`${card('right')} [data-k="timestamps"]`), 'arrival');
  assert.equal(await page.isVisible(`${card('right')} [data-k="timestamps-note"]`), true);
  assert.match(await page.textContent(`${card('right')} [data-k="timestamps-note"]`), /no sensor timestamp.*less precise/);
});
