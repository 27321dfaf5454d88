// A --registration file made without the reference tool (no
// ct_from_reference) on a station whose tool set has one: the registration is
// pending until the reference is first seen, then anchored there (the CT
// stays where the file put it) and follows a known motion of the phantom,
// without a live solve.

import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import fs from 'node:fs';
import path from 'node:path';
import { Station, artifactsDir, launchBrowser, makePhantom, tearDown, waitFor, sleep, writeToolSet } from './harness.mjs';
import { I3, apply, dist, fromMatrix, mm, mv, rotX, rotZ } from './rigid.mjs';
import { probeMarkers } from './scripted-agent.mjs';


// core::DemoReference(): ids 1..4 on a plate, origin 30 mm below it.
const REFERENCE = [[1, [0, 0, 30]], [2, [120, 0, 30]], [3, [-15, 75, 30]], [4, [90, 150, 60]]];
const PROBE = [[1, [0, 126.617, 16.553]], [2, [0, 177.277, 16.553]], [3, [-29.88, 226.424, 16.553]], [4, [29.403, 262.097, 16.553]]];
// The file's placement: some rigid CT-from-world (LPS mm from world mm).
const FILE = { R: mm(rotZ(0.2), [[0, 1, 0], [0, 0, -1], [-1, 0, 0]]), t: [-40, 25, 310] };

let station, browser, phantomDir, token, refPose = null;

function scene(t, centre) {
  const markers = probeMarkers({ tip: [centre[0], centre[1], centre[2] - 40], R: rotX(Math.PI / 2) });
  if (!refPose) return markers;
  return markers.concat(REFERENCE.map(([id, m]) => ({ id, xyz: apply(refPose, m) })));
}

before(async () => {
  phantomDir = makePhantom('reference-file', '2,2,3');
  const toolsPath = writeToolSet(path.join(phantomDir, 'tools.json'), [['probe', PROBE, {}], ['reference', REFERENCE, { role: 'reference' }]]);
  const registrationPath = path.join(phantomDir, 'registration.json');
  fs.writeFileSync(registrationPath, JSON.stringify({ ct_from_world: FILE, fre_mm: 0.4 }));
  station = await new Station('reference-file').start({ agents: false, ct: path.join(phantomDir, 'dicom'), tool: toolsPath, scene, args: ['--registration', registrationPath] });
  token = await station.instructorToken();
  assert.ok(token, 'the test instructor could not log in');
});

after(() => tearDown({ browser, station, dirs: [phantomDir] }));

const registration = async () => (await station.json('/api/registration', { headers: { Authorization: `Bearer ${token}` } })).body;

test('a file registration without ct_from_reference waits for the reference, then is anchored to it', async () => {
  let reg = await registration();
  assert.equal(reg.source, 'file');
  assert.equal(reg.reference.state, 'not_registered');
  assert.equal(reg.reference.pending, true);
  assert.equal(reg.ct_from_reference, undefined);

  station.startScripted();
  await station.waitForVisiblePoses();
  await sleep(500);
  assert.equal((await registration()).reference.pending, true, 'the probe alone anchors nothing');
  // The dashboard's live view says what it waits for.
  browser = await launchBrowser({ width: 1280, height: 900 });
  const { page } = browser;
  await station.loginDashboard(page);
  await page.waitForFunction(() => /anchored to it when it is first seen/.test(document.querySelector('#reference-status')?.textContent || ''),
    null, { timeout: 15000 });
  const centre = station.scripted.centre;
  refPose = { R: I3, t: [centre[0] + 110, centre[1] + 20, centre[2] - 60] };
  await waitFor(async () => (await registration()).reference?.state === 'tracking', { timeoutMs: 10000, what: 'reference state tracking' });
  await browser.page.waitForSelector('#reference-status[data-state="tracking"]', { timeout: 10000 });
  await sleep(500);
  reg = await registration();
  assert.equal(reg.reference.pending, false);
  assert.ok(reg.ct_from_reference, 'ct_from_reference is in force');
  // ct_from_reference = FILE * world_from_ref: the plate's origin maps to
  // FILE applied to its world position; and the CT has not moved.
  assert.ok(dist(reg.ct_from_reference.t, apply(FILE, refPose.t)) < 0.5, `ct_from_reference.t ${reg.ct_from_reference.t}`);
  const live = fromMatrix(reg.reference.ct_from_world);
  const x = [centre[0], centre[1], centre[2] - 50];
  assert.ok(dist(apply(live, x), apply(FILE, x)) < 0.5, 'anchoring keeps the file placement');
  fs.writeFileSync(path.join(artifactsDir, 'reference-file-anchored.json'), JSON.stringify(reg, null, 1));
});

test('the anchored file registration follows a known motion of the phantom', async () => {
  const centre = station.scripted.centre;
  const x = [centre[0], centre[1], centre[2] - 50];  // a world point on the phantom, before the move
  // 8 degrees about the vertical through the plate, then 30 mm along x.
  const R = rotZ((8 * Math.PI) / 180);
  const motion = { R, t: refPose.t.map((v, i) => v - mv(R, refPose.t)[i] + (i === 0 ? 30 : 0)) };
  refPose = { R: R, t: apply(motion, refPose.t) };
  await sleep(1500);
  const live = fromMatrix((await registration()).reference.ct_from_world);
  const err = dist(apply(live, apply(motion, x)), apply(FILE, x));
  assert.ok(err < 0.5, `the moved point maps to the same CT point (${err.toFixed(3)} mm)`);
  assert.ok(dist(apply(FILE, apply(motion, x)), apply(FILE, x)) > 20, 'the move is large');
});
