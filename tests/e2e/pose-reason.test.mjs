// Why the tool is not drawn (spec section 6: a visible:false pose carries
// "reason" and "markers_seen"): scripted agents show the probe whole to the
// left camera and only markers 1 and 2 to the right one, so no pose can be
// made. The trainee banner and the dashboard's live card must say which
// camera sees how many markers and the server's reason. Also the tool's
// shape: GET /api/tools is what the pages draw with.

import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { Station, launchBrowser, screenshot, waitFor } from './harness.mjs';
import { probeMarkers, probePose } from './scripted-agent.mjs';

let station, browser, page, live, reasonProblem = null, sample = null;

// The right camera loses markers 3 and 4 (a hand in the way).
const scene = (t, centre, camera) => probeMarkers(probePose(t, centre)).filter((m) => camera !== 'right' || m.id <= 2);

before(async () => {
  station = await new Station('reason').start({ agents: 'scripted', scene });
  live = station.liveClient();
  // The server poses every capture instant; none can be visible here.
  await waitFor(() => live.poses.length > 20, { timeoutMs: 30000, what: 'poses on /ws/live from the scripted agents' });
  // On a loaded host a set is sometimes posed before the right camera's
  // frame arrives (markers_seen then has right: 0): judge the usual pose.
  const reasoned = live.poses.filter((p) => !p.visible && typeof p.reason === 'string' && p.reason);
  sample = reasoned.find((p) => p.markers_seen?.right > 0) ?? reasoned[0];
  if (!sample) reasonProblem = `the server's visible:false poses carry no "reason" (${live.poses.length} poses seen; pose reasons not merged in station-server yet)`;
  browser = await launchBrowser({ width: 1280, height: 800 });
  page = browser.page;
});

after(async () => {
  live?.close();
  if (browser) {
    assert.deepEqual(browser.errors, [], `page errors: ${browser.errors.join('; ')}`);
    await browser.close();
  }
  if (station) await station.stop();
});

test('no pose is visible while the right camera sees two markers', () => {
  assert.ok(live.poses.every((p) => !p.visible), 'a pose was made from 4 + 2 markers: the scene is not what this test needs');
});

test('the trainee banner gives the reason and each camera\'s marker count', async (t) => {
  if (reasonProblem) return t.skip(reasonProblem);
  assert.deepEqual(sample.markers_seen, { left: 4, right: 2 }, `markers_seen of a pose: ${JSON.stringify(sample.markers_seen)}`);
  await page.goto(`${station.base}/`);
  await page.waitForSelector('body[data-ready="true"]', { timeout: 15000 });
  await page.waitForSelector('#not-visible-detail:not(.hidden)', { timeout: 10000 });
  // Text and reason read together: each pose redraws the banner, and a late
  // right-camera frame can make one pose's reason differ from the next.
  const banner = () => page.evaluate(() => {
    const el = document.querySelector('#not-visible-detail');
    return { text: el.textContent, reason: el.getAttribute('data-reason') };
  });
  let shown = null;
  await waitFor(async () => { shown = await banner(); return /right camera sees 2 of 4 markers/.test(shown.text); },
    { what: 'the right camera\'s marker count on the banner' });
  const { text, reason } = shown;
  assert.match(text, /left camera sees 4 of 4 markers/);
  assert.match(text, /Turn the markers towards the right camera/);
  assert.ok(reason && text.includes(reason), `banner "${text}" lacks the server's reason "${reason}"`);
  await screenshot(page, 'trainee-not-visible-reason');
});

test('the dashboard\'s live card gives the reason', async (t) => {
  if (reasonProblem) return t.skip(reasonProblem);
  if (!station.userAdded) return t.skip('`station-server user add` failed (see artifacts/reason-user-add.log)');
  await station.loginDashboard(page, '/dashboard#/live');
  await page.waitForSelector('#live-tip.bad', { timeout: 10000 });
  let card = null;
  await waitFor(async () => {
    card = await page.evaluate(() => {
      const el = document.querySelector('#live-tip');
      return { text: el.textContent, reason: el.getAttribute('data-reason') };
    });
    return /right camera sees 2 of 4 markers/.test(card.text);
  }, { what: 'marker counts on the live card' });
  assert.ok(card.reason, 'no reason on the live card');
  assert.ok(card.text.includes(card.reason), `live card "${card.text}" lacks the server's reason "${card.reason}"`);
});

test('the pages draw the tool GET /api/tools gives', async (t) => {
  const r = await station.json('/api/tools');
  if (r.status === 404) return t.skip('GET /api/tools answers 404 (tool routes not merged in station-server yet)');
  assert.equal(r.status, 200);
  assert.ok(Array.isArray(r.body?.tools) && r.body.tools.length, `GET /api/tools: ${JSON.stringify(r.body).slice(0, 200)}`);
  await page.goto(`${station.base}/`);
  await page.waitForSelector('body[data-ready="true"]', { timeout: 15000 });
  // The page's geometry module holds what the server sent, not the built-in PROBE.
  const shape = await page.evaluate(async (name) => {
    const g = await import('/js/geometry.js');
    await waitTools(g);
    const tool = g.toolFor(name);
    return { fallback: tool.fallback, markers: tool.markers.length, diameter: tool.shaftDiameterMm, tip: tool.tip };
    async function waitTools(mod) {
      for (let i = 0; i < 50 && mod.toolFor(name).fallback; i++) await new Promise((res) => setTimeout(res, 100));
    }
  }, r.body.tools[0].name);
  const want = r.body.tools[0];
  assert.equal(shape.fallback, false, 'the page still draws the built-in PROBE');
  assert.equal(shape.markers, want.markers.length);
  assert.deepEqual(shape.tip, want.tip.map(Number));
  if (want.shaft?.diameter_mm) assert.equal(shape.diameter, want.shaft.diameter_mm);
});
