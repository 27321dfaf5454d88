// Registration wizard against the real station-server with the project's hip
// phantom CT (station-ct phantom) and scripted agents whose probe tip is put
// on each fiducial bead of a phantom placed by a KNOWN transform (the default
// placement moved by 12 mm and 4 degrees): capture every bead in the page,
// solve, read FRE, accept, and check the views' P now put each bead's
// world position on the pixel of its CT position; then a session records
// that registration and the tip's closest approach to a CT target.

import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import fs from 'node:fs';
import path from 'node:path';
import { Station, launchBrowser, makePhantom, screenshot, tearDown, waitFor, sleep } from './harness.mjs';
import { apply, compose, inverse, project, rotX, rotZ } from './rigid.mjs';

// ---- small rigid-transform helpers (R row-major 3x3, t) ----

let station, browser, page, phantomDir, token;
let target = null;   // world position the scripted probe tip rests on (null: figure-eight)
let fiducials = [], ctFromWorldDefault = null, truth = null, viewsBefore = [];

before(async () => {
  phantomDir = makePhantom('registration', '1,1,2');
  station = await new Station('registration').start({
    agents: 'scripted', ct: path.join(phantomDir, 'dicom'),
    // Shaft up, markers to the cameras; the tip held on `target` when set.
    poseAt: (t, centre) => ({ tip: target || [centre[0] + 30 * Math.sin(t), centre[1], centre[2] - 40], R: rotX(Math.PI / 2) }),
  });
  await station.waitForVisiblePoses();
  token = await station.instructorToken();
  assert.ok(token, 'the test instructor could not log in');
  const reg = await station.json('/api/registration', { headers: { Authorization: `Bearer ${token}` } });
  assert.equal(reg.status, 200, JSON.stringify(reg.body));
  fiducials = reg.body.fiducials;
  assert.ok(fiducials.length >= 4, `phantom lists ${fiducials.length} fiducials`);
  assert.equal(reg.body.source, 'default');
  ctFromWorldDefault = reg.body.ct_from_world;
  // The phantom as it really lies: the default placement moved in the world by 12 mm and 4 degrees.
  const move = { R: rotZ((4 * Math.PI) / 180), t: [12, -5, 3] };
  truth = compose(ctFromWorldDefault, inverse(move));   // ct_from_world of the real phantom
  viewsBefore = await station.views();
  browser = await launchBrowser({ width: 1920, height: 1080 });
  page = browser.page;
});

after(() => tearDown({ browser, station, dirs: [phantomDir] }));

test('the wizard lists the phantom fiducials with the default placement in force', async () => {
  await station.loginDashboard(page);
  await page.waitForSelector('#session-form', { timeout: 10000 });
  await page.goto(`${station.base}/dashboard#/registration`);
  await page.waitForSelector('#fiducials .fiducial');
  assert.equal(await page.$$eval('#fiducials .fiducial', (n) => n.length), fiducials.length);
  assert.match(await page.textContent('#reg-in-force'), /default placement/);
});

test('capture each bead with the probe resting on it, solve, accept', async () => {
  for (const f of fiducials) {
    target = apply(inverse(truth), f.ct);   // where the bead is in the world
    // The page shows the tip resting on the bead, then a capture window passes.
    await waitFor(async () => {
      const xyz = ((await page.textContent('#reg-tip')) || '').split('mm')[0].split(',').map(Number);
      return xyz.length === 3 && Math.hypot(...xyz.map((v, k) => v - target[k])) < 0.5;
    }, { timeoutMs: 15000, what: `the page's tip readout at fiducial ${f.id} (${target.map((v) => v.toFixed(1))})` });
    await sleep(500);
    // As a user would, capture again if the station refused (a busy machine
    // may delay poses); the refusal's message is kept for the failure report.
    let done = false, refusals = [];
    for (let attempt = 0; attempt < 3 && !done; attempt++) {
      await page.click(`[data-capture="${f.id}"]`);
      done = await page.waitForSelector(`.fiducial.done[data-fiducial="${f.id}"]`, { timeout: 3000 }).then(() => true, () => false);
      if (!done) refusals.push(await page.$$eval('.toast-error', (ts) => ts.map((t) => t.textContent).join(' | ')));
    }
    if (!done) await screenshot(page, `registration-capture-${f.id}-failed`);
    assert.ok(done, `fiducial ${f.id} not captured: ${refusals.join(' / ')}`);
  }
  await screenshot(page, 'registration-captured');
  await page.click('#solve');
  await page.waitForSelector('#fre', { timeout: 10000 });
  const fre = parseFloat(await page.textContent('#fre'));
  assert.ok(fre < 0.5, `FRE ${fre} mm`);
  await screenshot(page, 'registration-solved');
  await page.click('#accept');
  await page.waitForSelector('#session-form', { timeout: 10000 });
});

test('the views follow: each bead world position projects where its CT position did', async () => {
  const reg = await station.json('/api/registration', { headers: { Authorization: `Bearer ${token}` } });
  assert.equal(reg.body.source, 'solved');
  const views = await station.views();
  assert.equal(views.length, viewsBefore.length);
  let worst = 0;
  for (let i = 0; i < views.length; i++) {
    for (const f of fiducials) {
      // Before: the CT point sat at the default world position; now at the real one.
      const wanted = project(viewsBefore[i].P, apply(inverse(ctFromWorldDefault), f.ct));
      const got = project(views[i].P, apply(inverse(truth), f.ct));
      worst = Math.max(worst, Math.hypot(got[0] - wanted[0], got[1] - wanted[1]));
    }
  }
  assert.ok(worst < 1.0, `worst bead reprojection ${worst.toFixed(2)} px`);
  // And the old P is off by the 12 mm move: the test would notice a P that did not follow.
  const stale = project(viewsBefore[0].P, apply(inverse(truth), fiducials[0].ct));
  const right = project(views[0].P, apply(inverse(truth), fiducials[0].ct));
  assert.ok(Math.hypot(stale[0] - right[0], stale[1] - right[1]) > 5, 'the views did not move');
});

test('a session records the solved registration and the closest approach to the CT targets', async () => {
  const auth = { Authorization: `Bearer ${token}`, 'Content-Type': 'application/json' };
  // The phantom's targets.json (beside its dicom/, written by station-ct phantom).
  const targets = JSON.parse(fs.readFileSync(path.join(phantomDir, 'targets.json'), 'utf8')).targets;
  const head = targets.find((t) => t.name === 'femoral head centre');
  assert.ok(head, 'the phantom lists the femoral head centre');
  const created = await station.json('/api/sessions', { method: 'POST', headers: auth, body: JSON.stringify({ trainee: 'Registration Test', task: 'touch the head centre' }) });
  assert.equal(created.status, 201, JSON.stringify(created.body));
  const id = created.body.id;
  // The tip rests 3 mm from the head centre (in the real phantom's placement).
  const centre = apply(inverse(truth), head.ct);
  target = [centre[0] + 3, centre[1], centre[2]];
  await sleep(300);
  assert.equal((await station.json(`/api/sessions/${id}/start`, { method: 'POST', headers: auth })).status, 200);
  await sleep(1500);
  assert.equal((await station.json(`/api/sessions/${id}/stop`, { method: 'POST', headers: auth })).status, 200);
  const session = await station.json(`/api/sessions/${id}`, { headers: auth });
  assert.equal(session.status, 200);
  assert.equal(session.body.registration.source, 'solved');
  const approach = session.body.metrics.targets.find((t) => t.name === 'femoral head centre');
  assert.ok(approach, `no closest approach in ${JSON.stringify(session.body.metrics.targets)}`);
  assert.ok(Math.abs(approach.closest_mm - 3) < 0.5, `closest approach ${approach.closest_mm} mm, expected 3`);
});

test('fiducials placed in 3D Slicer load into the wizard (an .fcsv in RAS)', async () => {
  await page.goto(`${station.base}/dashboard#/registration`);
  await page.waitForSelector('#reg-markups');
  // Three of the beads as Slicer saves them in RAS: x and y of LPS negated.
  const chosen = fiducials.slice(0, 3);
  const fcsv = ['# Markups fiducial file version = 4.11', '# CoordinateSystem = RAS',
    ...chosen.map((f, i) => `${i + 1},${-f.ct[0]},${-f.ct[1]},${f.ct[2]},0,0,0,1,1,1,0,F-${f.id},,`)].join('\n') + '\n';
  await page.setInputFiles('#reg-markups-file', { name: 'beads.fcsv', mimeType: 'text/plain', buffer: Buffer.from(fcsv) });
  await waitFor(async () => (await page.$$eval('#fiducials .fiducial', (n) => n.length)) === 3,
    { timeoutMs: 10000, what: 'the wizard listing the 3 uploaded fiducials' });
  await screenshot(page, 'registration-slicer-upload');
  const reg = await station.json('/api/registration', { headers: { Authorization: `Bearer ${token}` } });
  assert.deepEqual(reg.body.fiducials.map((f) => f.id), chosen.map((f) => f.id));
  reg.body.fiducials.forEach((f, i) => f.ct.forEach((v, k) => assert.ok(Math.abs(v - chosen[i].ct[k]) < 1e-9, `fiducial ${f.id} axis ${k}: ${v} vs ${chosen[i].ct[k]}`)));
  assert.ok(reg.body.fiducials.every((f) => f.world === null), 'the old captures were forgotten');
});
