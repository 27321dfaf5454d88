// The reference tool (dynamic reference frame) against the real
// station-server: the hip phantom CT, a tool set of the probe and a
// reference plate on the phantom, scripted agents showing both in the world.
// The fiducials are captured (REST) on a phantom placed by a KNOWN
// transform, solved relative to the reference; then the phantom and its
// reference are moved by a known rigid motion with the probe tip on the same
// CT point: the trainee view still draws the tip on that CT point's pixel.
// Hiding the reference shows "reference not seen" and keeps the transform.

import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import path from 'node:path';
import { Station, launchBrowser, makePhantom, screenshot, tearDown, waitFor, sleep, writeToolSet } from './harness.mjs';
import { I3, apply, compose, inverse, project, rotX, rotZ } from './rigid.mjs';
import { probeMarkers } from './scripted-agent.mjs';

// ---- small rigid-transform helpers (R row-major 3x3, t) ----

// core::DemoReference(): ids 1..4 on a plate, origin 30 mm below it.
const REFERENCE = [[1, [0, 0, 30]], [2, [120, 0, 30]], [3, [-15, 75, 30]], [4, [90, 150, 60]]];
const PROBE = { name: 'probe', markers: [[1, [0, 126.617, 16.553]], [2, [0, 177.277, 16.553]], [3, [-29.88, 226.424, 16.553]], [4, [29.403, 262.097, 16.553]]] };

let station, browser, page, phantomDir, token, views = [];
let probeTip = null;        // world point the probe tip rests on
let refPose = null;         // world_from_ref of the plate (null: hidden)
let ctFromWorldSolve = null;

function scene(t, centre) {
  const markers = probeMarkers({ tip: probeTip || [centre[0], centre[1], centre[2] - 40], R: rotX(Math.PI / 2) });
  if (!refPose) return markers;
  return markers.concat(REFERENCE.map(([id, m]) => ({ id, xyz: apply(refPose, m) })));
}

before(async () => {
  phantomDir = makePhantom('reference', '1,1,2');
  const toolsPath = writeToolSet(path.join(phantomDir, 'tools.json'), [['probe', PROBE.markers, {}], ['reference', REFERENCE, { role: 'reference' }]]);
  station = await new Station('reference').start({ agents: 'scripted', ct: path.join(phantomDir, 'dicom'), tool: toolsPath, scene });
  await station.waitForVisiblePoses();
  token = await station.instructorToken();
  assert.ok(token, 'the test instructor could not log in');
  views = await station.views();
  browser = await launchBrowser({ width: 1280, height: 900 });
  page = browser.page;
});

after(() => tearDown({ browser, station, dirs: [phantomDir] }));

const auth = () => ({ Authorization: `Bearer ${token}`, 'Content-Type': 'application/json' });

test('GET /api/tools names the reference; the registration is not relative to it yet', async () => {
  const tools = await station.json('/api/tools');
  assert.deepEqual(tools.body.tools.map((t) => [t.name, t.role ?? null]), [['probe', null], ['reference', 'reference']]);
  const centre = station.scripted.centre;
  refPose = { R: I3, t: [centre[0] + 110, centre[1] + 20, centre[2] - 60] };
  await waitFor(async () => (await station.json('/api/registration', { headers: auth() })).body?.reference?.state === 'not_registered',
    { timeoutMs: 10000, what: 'reference state not_registered' });
});

test('fiducials captured and solved relative to the reference', async () => {
  const reg = await station.json('/api/registration', { headers: auth() });
  const fiducials = reg.body.fiducials;
  assert.ok(fiducials.length >= 4, `phantom lists ${fiducials.length} fiducials`);
  // The phantom as it lies: the default placement moved by 10 mm and 3 degrees.
  const placed = { R: reg.body.ct_from_world.R, t: reg.body.ct_from_world.t };
  const truth = compose(placed, inverse({ R: rotZ((3 * Math.PI) / 180), t: [10, -4, 2] }));
  for (const f of fiducials) {
    probeTip = apply(inverse(truth), f.ct);
    await sleep(700);
    const c = await station.json(`/api/registration/fiducials/${f.id}`, { method: 'POST', headers: auth(), body: '{}' });
    assert.equal(c.status, 200, `capture ${f.id}: ${JSON.stringify(c.body)}`);
  }
  const solved = await station.json('/api/registration/solve', { method: 'POST', headers: auth(), body: '{}' });
  assert.equal(solved.status, 200, JSON.stringify(solved.body));
  assert.ok(solved.body.fre_mm < 0.5, `FRE ${solved.body.fre_mm}`);
  assert.ok(solved.body.ct_from_reference, 'the solve is relative to the reference');
  ctFromWorldSolve = { R: solved.body.ct_from_world.R, t: solved.body.ct_from_world.t };
  await waitFor(async () => (await station.json('/api/registration', { headers: auth() })).body?.reference?.state === 'tracking',
    { timeoutMs: 5000, what: 'reference state tracking' });
  views = await station.views();
});

// The drawn tip and where the view's P puts CT point `ct` placed by the solve.
async function drawnTipAndExpected(ct) {
  const drawn = await page.evaluate(() => {
    const c = document.querySelector('#fluoro');
    return c.dataset.tipPx ? { uv: c.dataset.tipPx.split(',').map(Number), view: c.dataset.view } : null;
  });
  if (!drawn) return null;
  const view = views.find((v) => v.id === drawn.view) || views[0];
  return { drawn: drawn.uv, expected: project(view.P, apply(inverse(ctFromWorldSolve), ct)), P: view.P };
}

test('moving the phantom with its reference keeps the tool on the CT', async () => {
  // A CT point inside the phantom: the fiducials' centroid (LPS mm).
  const fiducials = (await station.json('/api/registration', { headers: auth() })).body.fiducials;
  const target = fiducials.reduce((sum, f) => sum.map((v, i) => v + f.ct[i] / fiducials.length), [0, 0, 0]);
  const worldAtSolve = apply(inverse(ctFromWorldSolve), target);
  probeTip = worldAtSolve;
  await page.goto(`${station.base}/`);
  await page.waitForFunction(() => document.body.dataset.reference === 'tracking', null, { timeout: 15000 });
  await sleep(500);
  let at = await drawnTipAndExpected(target);
  assert.ok(at, 'the tip is drawn');
  const before = Math.hypot(at.drawn[0] - at.expected[0], at.drawn[1] - at.expected[1]);
  assert.ok(before <= 2.0, `before the move: drawn ${at.drawn} vs ${at.expected} (${before.toFixed(2)} px)`);

  // A bump: 6 degrees about the vertical through the plate, 25 mm along x, 15 mm along y.
  const motion = compose({ R: I3, t: refPose.t }, compose({ R: rotZ((6 * Math.PI) / 180), t: [25, 15, 0] }, { R: I3, t: refPose.t.map((v) => -v) }));
  refPose = compose(motion, refPose);
  probeTip = apply(motion, worldAtSolve);
  // Without the reference the tip would be drawn this far off.
  const off = Math.hypot(...project(at.P, probeTip).map((v, i) => v - at.expected[i]));
  assert.ok(off > 20, `the move shifts the uncorrected tip ${off.toFixed(1)} px`);
  await sleep(1500);
  at = await drawnTipAndExpected(target);
  const after = Math.hypot(at.drawn[0] - at.expected[0], at.drawn[1] - at.expected[1]);
  await screenshot(page, 'reference-moved');
  assert.ok(after <= 2.0, `after the move: drawn ${at.drawn} vs ${at.expected} (${after.toFixed(2)} px)`);
  assert.equal(await page.isVisible('#reference-lost'), false);
});

test('a hidden reference says so and keeps the last transform', async () => {
  const kept = (await station.json('/api/registration', { headers: auth() })).body.reference;
  refPose = null;
  await page.waitForSelector('#reference-lost:not(.hidden)', { timeout: 5000 });
  assert.match(await page.textContent('#reference-lost'), /reference not seen/);
  const now = (await station.json('/api/registration', { headers: auth() })).body.reference;
  assert.equal(now.state, 'not_seen');
  // The last transform before the reference went out of view: within the
  // pose noise of the one read just before hiding it (frames came between).
  const shift = Math.hypot(...[0, 1, 2].map((i) => now.ct_from_world[i][3] - kept.ct_from_world[i][3]));
  assert.ok(shift < 0.5, `the transform when hidden is ${shift.toFixed(3)} mm from the one just before`);
  await sleep(1000);
  const later = (await station.json('/api/registration', { headers: auth() })).body.reference;
  assert.equal(later.state, 'not_seen');
  for (let i = 0; i < 3; i++) for (let j = 0; j < 4; j++) {
    assert.ok(Math.abs(later.ct_from_world[i][j] - now.ct_from_world[i][j]) < 1e-9, 'the last transform is kept');
  }
  await screenshot(page, 'reference-not-seen');
});

test('the dashboard form sets several target views (keyboard), kept with the session', async () => {
  await station.loginDashboard(page);
  await page.waitForSelector('#session-form #target-add', { timeout: 10000 });
  // Three rows added from the keyboard, the middle one removed again.
  for (let i = 0; i < 3; i++) {
    await page.focus('#target-add');
    await page.keyboard.press('Enter');
  }
  assert.equal(await page.$$eval('#target-rows .target-row', (n) => n.length), 3);
  await page.focus('#target-rows .target-row:nth-child(2) .target-remove');
  await page.keyboard.press('Enter');
  assert.equal(await page.$$eval('#target-rows .target-row', (n) => n.length), 2);
  // The third row moved up to second place and is numbered so.
  assert.deepEqual(await page.$$eval('#target-rows .target-title', (n) => n.map((e) => e.textContent)),
    ['Target 1', 'Target 2']);
  assert.deepEqual(await page.$$eval('#target-rows .target-remove', (n) => n.map((e) => e.getAttribute('aria-label'))),
    ['Remove target view 1', 'Remove target view 2']);
  assert.equal(await page.getAttribute('#target-rows .target-row:nth-child(2) .target-tolerance', 'aria-label'),
    'Target view 2: tolerance, degrees');
  const row = (n) => `#target-rows .target-row:nth-child(${n})`;
  await page.selectOption(`${row(1)} select`, 'custom');
  await page.selectOption(`${row(2)} select`, 'custom');
  await page.fill(`${row(2)} .target-orbital`, '30');
  await page.fill(`${row(2)} .target-angular`, '-10');
  await page.fill(`${row(2)} .target-tolerance`, '3');
  await page.fill('#trainee', 'Reference Trainee');
  await page.click('#start-session');
  await page.waitForSelector('#session-control[data-state="running"]', { timeout: 10000 });
  const id = await page.getAttribute('#session-control', 'data-session-id');
  const session = await station.json(`/api/sessions/${id}`, { headers: auth() });
  assert.equal(session.status, 200, JSON.stringify(session.body));
  const views = session.body.target_views;
  assert.equal(views.length, 2, JSON.stringify(views));
  assert.deepEqual([views[1].orbital, views[1].angular, views[1].tolerance_deg], [30, -10, 3]);
  assert.equal(await page.$$eval('#session-targets li', (n) => n.length), 2);
  await screenshot(page, 'reference-target-views');
  const stopped = await station.json(`/api/sessions/${id}/stop`, { method: 'POST', headers: auth() });
  assert.ok(stopped.status === 200 || stopped.status === 202, JSON.stringify(stopped.body));
});
