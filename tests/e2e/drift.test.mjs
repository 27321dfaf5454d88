// Drift watch end to end (issue 13): a four-camera station whose server holds
// the rig's calibration while the scripted agents' camera "right" was bumped
// by 1 degree after it. Over REST and /ws/live: the server flags that camera
// and only it, the live re-solve of its pose (calibration job kind "camera")
// brings its residual back and the tip back to the truth, accept hot-swaps
// it, and rollback puts the earlier calibration back in force.
//
// The scripted agents project the probe's markers with the (bumped) truth and
// 0.3 px of centroid noise; the tool holds still at five known poses for the
// tip accuracy, and waves through the volume for the re-solve.

import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { Station, artifactsDir, launchBrowser, repoRoot, sleep, waitFor } from './harness.mjs';
import { workspaceCentre } from './scripted-agent.mjs';

// ---- small 3-D helpers (rows of R are the camera axes in the world) ----
const matVec = (R, v) => [0, 1, 2].map((i) => R[i][0] * v[0] + R[i][1] * v[1] + R[i][2] * v[2]);
const matMul = (A, B) => [0, 1, 2].map((i) => [0, 1, 2].map((j) => A[i][0] * B[0][j] + A[i][1] * B[1][j] + A[i][2] * B[2][j]));
const transpose = (A) => [0, 1, 2].map((i) => [0, 1, 2].map((j) => A[j][i]));
const add = (a, b) => a.map((v, i) => v + b[i]);
const sub = (a, b) => a.map((v, i) => v - b[i]);
const norm = (a) => Math.hypot(...a);
function axisAngle(axis, a) {
  const [x, y, z] = axis.map((v) => v / norm(axis));
  const c = Math.cos(a), s = Math.sin(a), C = 1 - c;
  return [[c + x * x * C, x * y * C - z * s, x * z * C + y * s], [y * x * C + z * s, c + y * y * C, y * z * C - x * s], [z * x * C - y * s, z * y * C + x * s, c + z * z * C]];
}
const rotX = (a) => axisAngle([1, 0, 0], a);
const rotY = (a) => axisAngle([0, 1, 0], a);
const rotZ = (a) => axisAngle([0, 0, 1], a);
const centreOf = (cam) => matVec(transpose(cam.R), cam.t).map((v) => -v);
// A camera with rotation R placed at world centre C.
const placed = (cam, R, C, extra = {}) => ({ ...cam, ...extra, R, t: matVec(R, C).map((v) => -v) });
// `cam` carried round the vertical axis through `p` by angle a.
const turned = (cam, a, p, name) => placed(cam, matMul(cam.R, transpose(rotZ(a))), add(p, matVec(rotZ(a), sub(centreOf(cam), p))), { name });
// `cam` turned by `deg` about an oblique axis through its centre (bumped).
const bumped = (cam, deg) => placed(cam, matMul(axisAngle([0.3, 1, 0.2], (deg * Math.PI) / 180), cam.R), centreOf(cam));
const angleDeg = (A, B) => {
  const M = matMul(A, transpose(B));
  return (Math.acos(Math.min(1, Math.max(-1, (M[0][0] + M[1][1] + M[2][2] - 1) / 2))) * 180) / Math.PI;
};

// ---- the rig: the demo's two cameras and their copies from behind ----
const demo = JSON.parse(fs.readFileSync(path.join(repoRoot, 'data', 'demo', 'calibration.json'), 'utf8'));
const centre = workspaceCentre(demo.cameras);
const rig = { ...demo, cameras: [...demo.cameras, ...demo.cameras.map((c) => turned(c, Math.PI, centre, `back-${c.name}`))].map((c) => ({ ...c, rms_px: 0.3 })) };
const withBump = (cal, name, deg) => ({ ...cal, cameras: cal.cameras.map((c) => (c.name === name ? bumped(c, deg) : c)) });
const truth1 = withBump(rig, 'right', 1.0);        // "right" bumped after calibration
const truth2 = withBump(truth1, 'left', 1.0);      // later "left" too
const NOISE_PX = 0.3;

// ---- what the tool does: still at known poses, or waving ----
const HOLDS = [
  { tip: [0, 0, -40], R: rotX(Math.PI / 2) },
  { tip: [50, -30, -30], R: matMul(rotZ(0.4), rotX(Math.PI / 2 + 0.2)) },
  { tip: [-45, 35, -55], R: matMul(rotZ(-0.5), rotX(Math.PI / 2 - 0.25)) },
  { tip: [30, 45, -20], R: matMul(rotY(0.3), rotX(Math.PI / 2)) },
  { tip: [-35, -40, -45], R: matMul(rotZ(1.2), rotX(Math.PI / 2 + 0.3)) },
];
let mode = 'wave';  // or an entry of HOLDS
// Around our centre of the rig (not the agents' estimate from the bumped truth).
function poseAt(t) {
  if (mode !== 'wave') return { tip: add(centre, mode.tip), R: mode.R };
  // Wide (the camera's pose is better determined from sightings spread
  // through the volume) but slow (<= 45 mm/s: the agents' frames of one
  // instant are up to half a frame period apart).
  const tip = add(centre, [140 * Math.sin(0.25 * t), 110 * Math.sin(0.37 * t + 0.5), -30 + 70 * Math.sin(0.2 * t)]);
  const R = matMul(matMul(rotZ(0.8 * Math.sin(0.25 * t)), rotX(Math.PI / 2 + 0.4 * Math.sin(0.4 * t))), rotY(0.4 * Math.sin(0.3 * t)));
  return { tip, R };
}

let station, dir, token, live, toolTip, browser;

// Our /ws/live client: drift and calibration events kept, poses into a window while one is open.
function liveClient(port) {
  const ws = new WebSocket(`ws://127.0.0.1:${port}/ws/live`);
  const c = { drift: [], cameras: null, window: null, ws };
  ws.onmessage = (e) => {
    const m = JSON.parse(e.data);
    if (m.type === 'pose' && c.window) c.window.push(m);
    else if (m.type === 'drift') c.drift.push(m);
    else if (m.type === 'cameras') c.cameras = m;
  };
  return c;
}

const rest = (method, p, body) => station.json(p, {
  method, headers: { Authorization: `Bearer ${token}`, 'Content-Type': 'application/json' }, body: body ? JSON.stringify(body) : undefined,
});
const cameras = async () => Object.fromEntries((await station.json('/api/cameras')).body.map((c) => [c.name, c]));
const drifting = async () => Object.entries(await cameras()).filter(([, c]) => c.drift?.drifting).map(([n]) => n).sort();

/** Tip error (mm) against the truth over the held poses: {rms, max}. */
async function tipError() {
  const errors = [];
  for (const hold of HOLDS) {
    mode = hold;
    await sleep(1500);  // the filter settles
    live.window = [];
    await sleep(800);
    const seen = live.window.filter((p) => p.visible && Array.isArray(p.tip));
    live.window = null;
    assert.ok(seen.length >= 5, `only ${seen.length} visible poses at a held pose`);
    const mean = [0, 1, 2].map((i) => seen.reduce((s, p) => s + p.tip[i], 0) / seen.length);
    errors.push(norm(sub(mean, add(add(centre, hold.tip), matVec(hold.R, toolTip)))));
  }
  mode = 'wave';
  return { rms: Math.sqrt(errors.reduce((s, e) => s + e * e, 0) / errors.length), max: Math.max(...errors) };
}

/** Runs a camera re-solve to its end: the job's JSON. */
async function resolve(camera, seconds = 12) {
  mode = 'wave';
  const started = await rest('POST', '/api/calibration/solve', { kind: 'camera', camera, seconds });
  assert.equal(started.status, 202, JSON.stringify(started.body));
  return waitFor(async () => {
    const j = (await rest('GET', `/api/calibration/jobs/${started.body.job}`)).body;
    return j.state !== 'running' ? j : null;
  }, { timeoutMs: 60000, intervalMs: 500, what: `the re-solve of ${camera}` });
}

async function startAgents(truth) {
  station.scripted?.stop();
  const file = path.join(dir, `truth-${Date.now()}.json`);
  fs.writeFileSync(file, JSON.stringify(truth));
  station.calibration = file;
  station.startScripted();
}

before(async () => {
  dir = fs.mkdtempSync(path.join(os.tmpdir(), 'station-drift-'));
  const calibration = path.join(dir, 'calibration.json');
  fs.writeFileSync(calibration, JSON.stringify(rig));
  station = await new Station('drift').start({ agents: false, calibration, poseAt, noisePx: NOISE_PX });
  token = await station.instructorToken();
  assert.ok(token, 'instructor login failed');
  const tools = (await station.json('/api/tools')).body.tools;
  toolTip = tools[0].tip;
  live = liveClient(station.port);
  await startAgents(truth1);
});

after(async () => {
  live?.ws.close();
  if (browser) {
    assert.deepEqual(browser.errors, [], `page errors: ${browser.errors.join('; ')}`);
    await browser.close();
  }
  await station?.stop();
  if (dir) fs.rmSync(dir, { recursive: true, force: true });
});

let before1 = null;

test('the bumped camera, and only it, is flagged: in GET /api/cameras and as a drift event', async () => {
  await waitFor(() => live.drift.some((m) => m.camera === 'right' && m.drifting), { timeoutMs: 40000, what: 'a drift event for camera right' });
  assert.deepEqual(await drifting(), ['right']);
  const cams = await cameras();
  const d = cams.right.drift;
  console.log(`# drifting right: live ${d.live_rms_px.toFixed(1)} px over ${d.threshold_px.toFixed(2)} px; others ${['left', 'back-left', 'back-right'].map((n) => cams[n].drift.live_rms_px.toFixed(2)).join(', ')} px`);
  assert.ok(d.live_rms_px > 10 && d.threshold_px < 2, JSON.stringify(d));
  for (const n of ['left', 'back-left', 'back-right']) assert.ok(cams[n].drift.live_rms_px < cams[n].drift.threshold_px, `${n}: ${JSON.stringify(cams[n].drift)}`);
  assert.deepEqual(live.drift.filter((m) => m.drifting).map((m) => m.camera), ['right']);
  // The periodic cameras message says it too (a client joining late hears no drift event).
  await waitFor(() => live.cameras?.cameras.find((c) => c.name === 'right')?.drift?.drifting, { timeoutMs: 5000, what: 'right drifting in the cameras message' });
  for (const n of ['left', 'back-left', 'back-right']) assert.equal(live.cameras.cameras.find((c) => c.name === n).drift.drifting, false, n);
  before1 = await tipError();
  console.log(`# tip error with right bumped: rms ${before1.rms.toFixed(3)} mm, max ${before1.max.toFixed(3)} mm`);
});

test('the dashboard warns on the bumped camera\'s card and runs the re-solve from the keyboard', async () => {
  browser = await launchBrowser({ width: 1600, height: 1000 });
  const { page } = browser;
  await station.loginDashboard(page);
  const box = '.camera-card[data-camera="right"] .drift-box';
  await page.waitForSelector(`${box}[data-drifting="true"]:not(.hidden)`, { timeout: 15000 });
  const text = await page.textContent(box);
  assert.doesNotMatch(text, /null|undefined|NaN/);
  assert.match(text, /Camera moved\?/);
  assert.match(text, /live reprojection residual of the tool is [0-9.]+ px, over the [0-9.]+ px its calibration allows/);
  for (const n of ['left', 'back-left', 'back-right']) assert.equal(await page.$(`.camera-card[data-camera="${n}"] .drift-box:not(.hidden)`), null, `${n} shows a drift warning`);
  const shot = (name) => page.locator('.camera-card[data-camera="right"]').screenshot({ path: path.join(artifactsDir, `${name}.png`) });
  await shot('drift-warning');
  await page.focus(`${box} [data-action="resolve"]`);
  await page.keyboard.press('Enter');
  await page.waitForSelector(`${box}[data-job="running"]`, { timeout: 5000 });
  await page.waitForSelector(`${box}[data-job="done"]`, { timeout: 40000 });
  assert.match(await page.textContent(`${box} [data-k="resolve-result"]`), /reprojection [0-9.]+ → [0-9.]+ px/);
  assert.doesNotMatch(await page.textContent(box), /null|undefined|NaN/);
  assert.ok(await page.$(`${box} .calib-card[data-pass="true"]`), 'no passing result card');
  await shot('drift-resolved');
  // Discarded here: the REST test below accepts its own re-solve.
  await page.focus(`${box} [data-action="discard-resolve"]`);
  await page.keyboard.press('Enter');
  await page.waitForSelector(`${box}[data-job="none"]`, { timeout: 5000 });
});

test('re-solve errors are clear: unknown camera, bad option, the tool out of view', async () => {
  const unknown = await rest('POST', '/api/calibration/solve', { kind: 'camera', camera: 'nosuch' });
  assert.equal(unknown.status, 404);
  assert.match(unknown.body.error, /not in the calibration in force/);
  const bad = await rest('POST', '/api/calibration/solve', { kind: 'camera', camera: 'right', seconds: 0 });
  assert.equal(bad.status, 422);
  station.scripted.setScene(() => []);
  const hidden = await resolve('right', 2);
  station.scripted.setScene(null);
  assert.equal(hidden.state, 'failed');
  assert.match(hidden.error, /wave the tool in view of this camera and the others/);
});

let entry1 = null;

test('the re-solve restores the residual and the tip; accept hot-swaps it', async () => {
  const job = await resolve('right');
  assert.equal(job.state, 'done', job.error);
  const r = job.result;
  console.log(`# re-solve right: ${r.sightings} sightings, ${r.points} views, ${r.rms_before_px.toFixed(2)} -> ${r.rms_after_px.toFixed(2)} px, turned ${r.rotation_change_deg.toFixed(3)} deg, centre ${r.centre_change_mm.toFixed(2)} mm`);
  assert.ok(r.rms_before_px > 10 && r.rms_after_px < 1.0, JSON.stringify(r));
  assert.ok(Math.abs(r.rotation_change_deg - 1.0) < 0.1, `turned ${r.rotation_change_deg} deg`);
  const solved = r.calibration.cameras.find((c) => c.name === 'right');
  const trueRight = truth1.cameras.find((c) => c.name === 'right');
  // Of the 1 degree, what is left (sightings of a 4-marker probe in a few
  // hundred mm trade a little rotation for centre position).
  const rotationError = angleDeg(solved.R, trueRight.R), centreError = norm(sub(centreOf(solved), centreOf(trueRight)));
  console.log(`# re-solved right against the truth: rotation ${rotationError.toFixed(3)} deg, centre ${centreError.toFixed(2)} mm`);
  assert.ok(rotationError < 0.25, `rotation error ${rotationError} deg`);
  assert.ok(job.card.pass && job.card.command === 'camera', JSON.stringify(job.card));

  const accepted = await rest('POST', `/api/calibration/jobs/${job.job}/accept`);
  assert.equal(accepted.status, 200, JSON.stringify(accepted.body));
  entry1 = accepted.body.entry.id;
  await waitFor(() => live.drift.some((m) => m.camera === 'right' && !m.drifting), { timeoutMs: 10000, what: 'the drift flag of right cleared' });
  await sleep(6000);  // longer than the watch's window and hold
  assert.deepEqual(await drifting(), []);
  const d = (await cameras()).right.drift;
  assert.ok(d.samples > 0 && d.live_rms_px < d.threshold_px, JSON.stringify(d));
  const after1 = await tipError();
  console.log(`# tip error after the re-solve: rms ${after1.rms.toFixed(3)} mm, max ${after1.max.toFixed(3)} mm (before ${before1.rms.toFixed(3)} mm)`);
  assert.ok(after1.rms <= 0.35, `tip RMS ${after1.rms} mm after the re-solve`);
  assert.equal((await rest('GET', '/api/calibration/history')).body.current, entry1);
});

test('rollback puts the earlier calibration back in force', async () => {
  // "left" is bumped too: flagged, re-solved, accepted; rolling back to the
  // first re-solve brings its flag back.
  live.drift.length = 0;
  await startAgents(truth2);
  await waitFor(() => live.drift.some((m) => m.camera === 'left' && m.drifting), { timeoutMs: 40000, what: 'a drift event for camera left' });
  assert.deepEqual(await drifting(), ['left']);
  const job = await resolve('left');
  assert.equal(job.state, 'done', job.error);
  const accepted = await rest('POST', `/api/calibration/jobs/${job.job}/accept`);
  assert.equal(accepted.status, 200);
  await sleep(6000);
  assert.deepEqual(await drifting(), []);
  live.drift.length = 0;
  const back = await rest('POST', '/api/calibration/rollback', { id: entry1 });
  assert.equal(back.status, 200, JSON.stringify(back.body));
  assert.equal((await rest('GET', '/api/calibration/history')).body.current, entry1);
  await waitFor(() => live.drift.some((m) => m.camera === 'left' && m.drifting), { timeoutMs: 20000, what: 'left flagged again after the rollback' });
  assert.deepEqual(await drifting(), ['left']);
});
