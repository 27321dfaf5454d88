// The dashboard's set-up wizard (issue 13, docs/setup.md) clicked through
// against the real station-server started with no calibration (--setup):
// chessboard stills from scripted agents (scripted-agent.mjs renders them
// through the demo lens), then real pi-agent processes rendering the `sim:`
// set-up scenes of the demo rig (data/demo/calibration.json), restarted
// with another scene between steps as a technician changes what is held
// up: a 250 mm wand, the calibration frame of data/demo/frame.json lying
// still, the probe pivoting in a divot, at rest, touching one point. In the
// page only (REST only reads state for the assertions): lens files loaded,
// stills taken and solved per camera, the wand capture with its coverage
// maps, solve, card, a reload returning to the same place, accept; the
// world frame by keyboard alone; the tool tip; the verification report
// (jitter, wand length, repeatability, capture-to-pose latency), accepted;
// history and a roll-back.
//
// Screenshots (1280 x 800) go to artifacts/setup-*.png; with
// STATION_SCREENSHOTS=DIR (relative to the repository root, e.g.
// docs/images) they are also written there for docs/setup.md
// (`npm run screenshots`).

import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import fs from 'node:fs';
import path from 'node:path';
import { spawnSync } from 'node:child_process';
import os from 'node:os';
import { Station, INSTRUCTOR, launchBrowser, screenshot, waitFor, sleep, artifactsDir, binary, repoRoot } from './harness.mjs';
import { observe, workspaceCentre, renderBoardStill } from './scripted-agent.mjs';
import { WAND_MM, wand, frame, pivot } from './setup-scenes.mjs';

let station, browser, page, token, workDir, problem = null;
const SHOTS = process.env.STATION_SCREENSHOTS ? path.resolve(repoRoot, process.env.STATION_SCREENSHOTS) : null;
const truthCalibration = JSON.parse(fs.readFileSync(path.join(repoRoot, 'data', 'demo', 'calibration.json'), 'utf8'));
const truthTool = JSON.parse(fs.readFileSync(path.join(repoRoot, 'data', 'demo', 'tool.json'), 'utf8'));

// ---- helpers ----

const step = (id) => `.setup-step[data-step="${id}"]`;
const captureSel = (kind, label = '') => `.setup-capture[data-capture-kind="${kind}"][data-capture-label="${label}"]`;
const jobSel = (key) => `.setup-job[data-job-key="${key}"]`;

async function shot(name) {
  const file = await screenshot(page, `setup-${name}`);
  if (SHOTS) {
    fs.mkdirSync(SHOTS, { recursive: true });
    fs.copyFileSync(file, path.join(SHOTS, `setup-${name}.png`));
  }
  return file;
}

/** Waits for a job box to finish; fails at once with the job's error when it failed. */
async function waitForJob(key, timeoutMs = 120000) {
  const state = await waitFor(async () => {
    const s = await page.getAttribute(jobSel(key), 'data-state');
    // A solve the server refused never becomes a job: its words are in the box.
    if (s === 'none' && await page.isVisible(`${jobSel(key)} .setup-error`)) return 'refused';
    return ['done', 'accepted', 'failed', 'cancelled'].includes(s) ? s : null;
  }, { timeoutMs, intervalMs: 250, what: `the ${key} solve` });
  assert.ok(state === 'done' || state === 'accepted', `the ${key} solve ${state}: ${await page.textContent(`${jobSel(key)} .setup-error`)}`);
  return state;
}

// The count the page shows (its data-value; the text "seen by 2 or more cameras: N" has a 2 of its own).
const multiSeen = async (kind, label = '') => {
  const v = await page.getAttribute(`${captureSel(kind, label)} [data-k="samples-multi"]`, 'data-value');
  return v ? Number(v) : NaN;
};
const cellsVisited = (kind, label = '') => page.$$eval(`${captureSel(kind, label)} canvas.heatmap`, (cs) => cs.map((c) => Number(c.dataset.cellsVisited || 0)));

/** Starts a capture in the page, waits until `enough()` holds, stops it. Returns the capture id. */
async function record(kind, label, enough, what, timeoutMs = 60000) {
  const box = captureSel(kind, label);
  await page.click(`${box} [data-action="start-capture"]`);
  await page.waitForSelector(`${box}[data-state="recording"]`, { timeout: 10000 });
  await waitFor(enough, { timeoutMs, intervalMs: 250, what });
  const id = await page.getAttribute(box, 'data-capture-id');
  if (await page.getAttribute(box, 'data-state') === 'recording') await page.click(`${box} [data-action="stop-capture"]`);
  await page.waitForSelector(`${box}[data-state="stopped"]`, { timeout: 10000 });
  return id;
}

/** Presses Tab until the focus is on `selector` (what a keyboard user does); fails when it never gets there. */
async function tabTo(selector, max = 80) {
  for (let i = 0; i < max; i++) {
    await page.keyboard.press('Tab');
    if (await page.evaluate((s) => !!document.activeElement?.matches(s), selector)) return;
  }
  throw new Error(`${selector} is not reached with Tab (${max} presses)`);
}

async function api(pathname, options = {}) {
  return station.json(pathname, { ...options, headers: { Authorization: `Bearer ${token}`, 'Content-Type': 'application/json', ...(options.headers || {}) } });
}

/** Restarts the two sim: agents rendering `scene` (the technician holds up something else). */
async function agents(scene, extra = '', { config = null } = {}) {
  await station.stopAgents();
  station.startSimAgents(`scene=${scene},fps=15,clutter=0,decoys=0,noise=2${extra}`, { config });
  await waitFor(async () => {
    const r = await station.json('/api/cameras');
    return r.status === 200 && r.body.filter((c) => c.connected && c.fps > 3).length === 2;
  }, { timeoutMs: 30000, what: `both ${scene} agents streaming` });
}

// ---- the run ----

before(async () => {
  workDir = fs.mkdtempSync(path.join(os.tmpdir(), 'station-setup-ui-'));
  station = await new Station('setup').start({ agents: false, setup: true, noisePx: 0.2 });
  token = await station.instructorToken();
  if (!token) problem = `cannot log in as the test instructor (user add ${station.userAdded ? 'worked' : 'failed'}; see artifacts/setup-user-add.log)`;
  // Chessboard stills come from the scripted agents (the sim: source renders no board).
  station.startScripted();
  await waitFor(async () => (await station.json('/api/cameras')).body?.filter?.((c) => c.connected).length === 2,
    { timeoutMs: 20000, what: 'both scripted agents connected' });
  browser = await launchBrowser({ width: 1280, height: 800 });
  page = browser.page;
});

after(async () => {
  if (browser) {
    assert.deepEqual(browser.errors, [], `page errors: ${browser.errors.join('; ')}`);
    await browser.close();
  }
  if (station) await station.stop();
  if (workDir) fs.rmSync(workDir, { recursive: true, force: true });
});

// The scenes themselves, through the `calib` CLI (no server routes needed):
// so a failure further down is the server's or the page's, not the scene's.
test('the scripted scenes calibrate with the calib CLI: wand, frame, pivot, chessboard stills', () => {
  const calibration = JSON.parse(fs.readFileSync(station.calibration, 'utf8'));
  const dir = fs.mkdtempSync(path.join(os.tmpdir(), 'station-e2e-scenes-'));
  const c = workspaceCentre(calibration.cameras);
  const record = (name, scene, seconds) => {
    const lines = [];
    let seq = 0;
    for (let i = 0; i < seconds * 30; i++) {
      const t_us = 1765000000000000 + Math.round((i / 30) * 1e6);
      for (const cam of calibration.cameras) lines.push(JSON.stringify({ type: 'frame', camera: cam.name, seq: seq++, t_us, markers: observe(cam, scene(i / 30, c, cam.name), 0.2) }));
    }
    fs.writeFileSync(path.join(dir, `${name}.jsonl`), `${lines.join('\n')}\n`);
    return path.join(dir, `${name}.jsonl`);
  };
  const calib = (args) => {
    const r = spawnSync(binary('calib'), args, { encoding: 'utf8', timeout: 60000 });
    const out = `${r.stdout}${r.stderr}`;
    assert.equal(r.status, 0, `calib ${args[0]}: ${out}`);
    assert.match(out, /quality: PASS/, `calib ${args[0]}: ${out}`);
    return out;
  };
  try {
    const cams = calibration.cameras.map((cam) => {
      const f = path.join(dir, `${cam.name}.cam.json`);
      fs.writeFileSync(f, JSON.stringify({ name: cam.name, width: cam.width, height: cam.height, K: cam.K, dist: cam.dist }));
      return f;
    });
    const out = calib(['wand', '--recording', record('wand', wand, 15), '--wand-length', String(WAND_MM), '--intrinsics', ...cams, '-o', path.join(dir, 'wand.json')]);
    assert.match(out, /wand length error: mean [-+]0\.0\d+ mm, SD 0\.[0-3]\d* mm/, out);
    // The frame lying still, labelled and aligned onto the wand solve: the cameras land where the truth has them.
    calib(['frame', '--recording', record('frame', frame, 2), '--calibration', path.join(dir, 'wand.json'),
      '--frame', path.join(path.dirname(station.calibration), 'frame.json'), '-o', path.join(dir, 'framed.json')]);
    const centre = (cam) => [0, 1, 2].map((j) => -(cam.R[0][j] * cam.t[0] + cam.R[1][j] * cam.t[1] + cam.R[2][j] * cam.t[2]));
    const framed = JSON.parse(fs.readFileSync(path.join(dir, 'framed.json'), 'utf8'));
    for (const cam of calibration.cameras) {
      const got = centre(framed.cameras.find((x) => x.name === cam.name)), want = centre(cam);
      assert.ok(Math.hypot(...got.map((v, i) => v - want[i])) < 3, `${cam.name} centre ${got} after the frame, true ${want}`);
    }
    const pivotOut = calib(['pivot', '--recording', record('pivot', pivot, 15), '--calibration', station.calibration,
      '--tool', path.join(path.dirname(station.calibration), 'tool.json'), '-o', path.join(dir, 'tool.json')]);
    const tip = JSON.parse(fs.readFileSync(path.join(dir, 'tool.json'), 'utf8')).tip;
    assert.ok(Math.hypot(...tip) < 0.3, `pivot tip ${tip} (true: the origin): ${pivotOut}`);
    const left = calibration.cameras[0];
    for (let k = 0; k < 9; k++) fs.writeFileSync(path.join(dir, `still-${k}.png`), renderBoardStill(left, k));
    calib(['intrinsics', '--images', path.join(dir, 'still-*.png'), '--board', '9x6', '--square', '25', '--camera', left.name, '-o', path.join(dir, 'left-solved.cam.json')]);
    const solved = JSON.parse(fs.readFileSync(path.join(dir, 'left-solved.cam.json'), 'utf8'));
    assert.ok(Math.abs(solved.K[0][0] / left.K[0][0] - 1) < 0.005, `fx ${solved.K[0][0]} from the rendered stills, true ${left.K[0][0]}`);
  } finally {
    fs.rmSync(dir, { recursive: true, force: true });
  }
});

test('the Set-up tab is reached by keyboard and its steps are tabs', async (t) => {
  if (problem) return t.skip(problem);
  await page.goto(`${station.base}/dashboard`);
  await page.fill('#login-user', INSTRUCTOR.user);
  await page.fill('#login-password', INSTRUCTOR.password);
  await page.press('#login-password', 'Enter');
  await page.waitForSelector('#session-form', { timeout: 10000 });
  await page.keyboard.press('u');
  await page.waitForSelector('.setup[data-ready="true"]', { timeout: 10000 });
  // Nothing accepted yet: the wizard opens on the first step.
  await page.waitForSelector(step('intrinsics'));
  const tabs = await page.$$eval('[role="tab"]', (list) => list.map((b) => ({ id: b.dataset.step, selected: b.getAttribute('aria-selected') })));
  assert.deepEqual(tabs.map((x) => x.id), ['intrinsics', 'wand', 'frame', 'tool', 'verify', 'history']);
  // Arrow key to the next step, Enter opens it; focus stays on the tab.
  await page.focus('#step-tab-intrinsics');
  await page.keyboard.press('ArrowRight');
  assert.equal(await page.evaluate(() => document.activeElement.id), 'step-tab-wand');
  await page.keyboard.press('Enter');
  await page.waitForSelector(step('wand'));
  assert.equal(await page.evaluate(() => location.hash), '#/setup/wand');
  assert.equal(await page.evaluate(() => document.activeElement.id), 'step-tab-wand');
  await page.keyboard.press('ArrowLeft');
  await page.keyboard.press(' ');
  await page.waitForSelector(step('intrinsics'));
});

test('step 1: chessboard stills through the agents, one intrinsics solve per camera', async (t) => {
  if (problem) return t.skip(problem);
  const STILLS = 10;
  await page.click(`${captureSel('board')} [data-action="start-capture"]`);
  await page.waitForSelector(`${captureSel('board')}[data-state="recording"]`, { timeout: 10000 });
  // The scripted agents answer each request with a rendered chessboard (9 x 6 inner corners, 25 mm).
  for (const cam of ['left', 'right']) {
    for (let k = 1; k <= STILLS; k++) {
      await page.click(`[data-action="take-still"][data-camera="${cam}"]`);
      await waitFor(async () => Number(await page.getAttribute(`.setup-camera[data-camera="${cam}"]`, 'data-stills')) >= k,
        { timeoutMs: 20000, intervalMs: 200, what: `${cam} still ${k} uploaded (agent log: artifacts/setup-server.log)` });
    }
  }
  for (const cam of ['left', 'right']) {
    const key = `intrinsics:${cam}`;
    await page.click(`.setup-job[data-job-key="${key}"] [data-action="solve"]`);
    await waitForJob(key);
    const card = `.setup-job[data-job-key="${key}"] .calib-card`;
    assert.equal(await page.getAttribute(card, 'data-pass'), 'true', `${cam} intrinsics card: ${await page.textContent(card)}`);
  }
  await page.locator('.setup-camera[data-camera="left"] .setup-job').scrollIntoViewIfNeeded();
  await shot('1-lenses');
  for (const cam of ['left', 'right']) {
    await page.click(`.setup-job[data-job-key="intrinsics:${cam}"] [data-action="accept"]`);
    await page.waitForSelector(`.setup-job[data-job-key="intrinsics:${cam}"][data-state="accepted"]`, { timeout: 10000 });
  }
});

test('step 1: or each camera\'s lens loaded from a .cam.json (the wand uses these)', async (t) => {
  if (problem) return t.skip(problem);
  const calibration = JSON.parse(fs.readFileSync(station.calibration, 'utf8'));
  for (const cam of calibration.cameras) {
    // What `calib intrinsics` writes: one camera entry without R and t.
    const file = path.join(artifactsDir, `setup-${cam.name}.cam.json`);
    fs.writeFileSync(file, JSON.stringify({ name: cam.name, width: cam.width, height: cam.height, K: cam.K, dist: cam.dist, rms_px: 0.2 }));
    await page.setInputFiles(`#cam-file-${cam.name}`, file);
    await waitFor(async () => /loaded/.test(await page.textContent(`.setup-camera[data-camera="${cam.name}"] [data-k="loaded"]`)),
      { what: `${cam.name} lens loaded (error: ${await page.textContent(`.setup-camera[data-camera="${cam.name}"] .setup-error`).catch(() => '')})` });
  }
  // A file that is not JSON: the error shows beside the camera, the page lives on.
  const bad = path.join(artifactsDir, 'setup-bad.cam.json');
  fs.writeFileSync(bad, '{"name": "left", K: oops');
  await page.setInputFiles('#cam-file-left', bad);
  await page.waitForSelector('.setup-camera[data-camera="left"] .setup-error:not(.hidden)');
  assert.match(await page.textContent('.setup-camera[data-camera="left"] .setup-error'), /not JSON/);
});

test('step 2: wand capture with live coverage, solve, card, reload resumes, accept', { timeout: 240000 }, async (t) => {
  if (problem) return t.skip(problem);
  await agents('wand', ',path=random');
  await page.click('#step-tab-wand');
  await page.waitForSelector(step('wand'));
  await record('wand', '', async () => {
    const visited = await cellsVisited('wand');
    const enough = visited.length === 2 && Math.min(...visited) >= 10 && (await multiSeen('wand')) >= 150;
    if (enough) await shot('2-wand-capture');   // still recording, the grids filled
    return enough;
  }, 'wand samples seen by both cameras (150) and 10 image cells visited per camera', 90000);
  // What the page showed is what the server counted.
  const id = await page.getAttribute(captureSel('wand'), 'data-capture-id');
  const counted = (await api(`/api/captures/${id}`)).body;
  assert.equal(await multiSeen('wand'), counted.samples_multi, JSON.stringify(counted));
  // A solve with a nonsense wand length is refused by the server; its words show next to the step.
  await page.fill('#wand-length', '-5');
  await page.click(`${jobSel('wand')} [data-action="solve"]`);
  await page.waitForSelector(`${jobSel('wand')} .setup-error:not(.hidden)`, { timeout: 10000 });
  assert.match(await page.textContent(`${jobSel('wand')} .setup-error`), /wand_length_mm/);
  await page.fill('#wand-length', String(WAND_MM));
  await page.click(`${jobSel('wand')} [data-action="solve"]`);
  await waitForJob('wand');
  const card = `${jobSel('wand')} .calib-card`;
  await page.waitForSelector(card);
  assert.equal(await page.getAttribute(card, 'data-pass'), 'true', `wand card: ${await page.textContent(card)}`);
  for (const cam of ['left', 'right']) {
    const rms = Number(await page.textContent(`${card} tr[data-camera="${cam}"] td:nth-child(2)`));
    // Rendered spheres' centroids: a few hundredths of a pixel (setup-workflow.test.mjs prints the cards).
    assert.ok(Number.isFinite(rms) && rms < 0.5, `${cam} RMS ${rms} px`);
  }
  const sd = Number(await page.textContent(`${card} [data-metric="length_sd_mm"]`).then((s) => s.split(' ')[0]));
  console.log(`wand card: ${(await page.$$eval(`${card} .card-summary li`, (li) => li.map((x) => x.textContent))).slice(0, 4).join(' | ')}`);
  assert.ok(sd < 1.0, `wand length SD ${sd} mm`);
  await page.locator(jobSel('wand')).scrollIntoViewIfNeeded();
  await shot('2-wand-card');
  // Resumable: a reload shows the same solved job and its card.
  await page.reload();
  await page.waitForSelector('.setup[data-ready="true"]', { timeout: 10000 });
  await page.waitForSelector(`${jobSel('wand')}[data-state="done"] .calib-card`, { timeout: 10000 });
  assert.equal(await page.getAttribute(captureSel('wand'), 'data-state'), 'stopped');
  await page.click(`${jobSel('wand')} [data-action="accept"]`);
  await page.waitForSelector(`${jobSel('wand')}[data-state="accepted"]`, { timeout: 10000 });
  const history = await api('/api/calibration/history');
  assert.equal(history.body.entries[0].kind, 'wand');
  assert.equal(history.body.current, history.body.entries[0].id);
  assert.ok((await station.json('/api/cameras')).body.every((c) => c.calibrated), 'cameras calibrated after the wand');
  // The next visit without a step in the address opens the next step.
  await page.goto(`${station.base}/dashboard#/setup`);
  await page.waitForSelector(step('frame'), { timeout: 10000 });
});

test('step 3: world frame from 30+ stills of the frame, by keyboard alone', { timeout: 180000 }, async (t) => {
  if (problem) return t.skip(problem);
  // The frame's 12 markers share one colour: the agents report every blob of it.
  const markers = JSON.parse(fs.readFileSync(path.join(repoRoot, 'deploy', 'env', 'markers.json'), 'utf8'));
  const config = path.join(workDir, 'frame-markers.json');
  fs.writeFileSync(config, JSON.stringify({ ...markers, max_per_id: 16 }));
  await agents('frame', `,frame=${path.join(repoRoot, 'data', 'demo', 'frame.json')}`, { config });
  await page.waitForSelector(step('frame'));
  // From the top of the page: Tab to the step's buttons, Enter presses them.
  await page.evaluate(() => document.activeElement?.blur());
  const box = captureSel('frame');
  await tabTo(`${box} [data-action="start-capture"]`);
  await page.keyboard.press('Enter');
  await page.waitForSelector(`${box}[data-state="recording"]`, { timeout: 10000 });
  await waitFor(async () => (await multiSeen('frame')) >= 40, { timeoutMs: 30000, intervalMs: 250, what: '40 frame stills' });
  await tabTo(`${box} [data-action="stop-capture"]`);
  await page.keyboard.press('Enter');
  await page.waitForSelector(`${box}[data-state="stopped"]`, { timeout: 10000 });
  await tabTo(`${jobSel('frame')} [data-action="solve"]`);
  await page.keyboard.press('Enter');
  await waitForJob('frame');
  const card = `${jobSel('frame')} .calib-card`;
  assert.equal(await page.getAttribute(card, 'data-pass'), 'true', `frame card: ${await page.textContent(card)}`);
  await page.locator(jobSel('frame')).scrollIntoViewIfNeeded();
  await shot('3-frame');
  await tabTo(`${jobSel('frame')} [data-action="accept"]`);
  await page.keyboard.press('Enter');
  await page.waitForSelector(`${jobSel('frame')}[data-state="accepted"]`, { timeout: 10000 });
  const history = (await api('/api/calibration/history')).body;
  assert.equal(history.entries[0].kind, 'frame');
  assert.equal(history.current, history.entries[0].id);
});

test('step 4: tool tip from a pivot, RMSE, accept saves the tool', { timeout: 180000 }, async (t) => {
  if (problem) return t.skip(problem);
  await agents('pivot');
  await page.click('#step-tab-tool');
  await page.waitForSelector(step('tool'));
  await record('pivot', '', async () => (await multiSeen('pivot')) >= 200, '200 pivot samples seen by both cameras', 60000);
  await page.click(`${jobSel('tool')} [data-action="solve"]`);
  await waitForJob('tool');
  const rmse = Number((await page.textContent(`${jobSel('tool')} [data-metric="rmse_mm"]`)).split(' ')[0]);
  // The per-pose residual is the tip's jitter at this centroid noise (~0.7 mm, setup-workflow.test.mjs).
  assert.ok(rmse < 1.5, `pivot RMSE ${rmse} mm`);
  await page.locator(jobSel('tool')).scrollIntoViewIfNeeded();
  await shot('4-tool');
  await page.click(`${jobSel('tool')} [data-action="accept"]`);
  await page.waitForSelector(`${jobSel('tool')}[data-state="accepted"]`, { timeout: 10000 });
  const tools = await station.json('/api/tools');
  assert.equal(tools.status, 200);
  const tipError = Math.hypot(...tools.body.tools[0].tip.map((v, i) => v - truthTool.tip[i]));
  assert.ok(tipError < 2.5, `solved tip ${tools.body.tools[0].tip} vs the true ${truthTool.tip}: ${tipError.toFixed(2)} mm`);
});

test('step 5: verification tests, the pass/fail report, accepted with the calibration', { timeout: 300000 }, async (t) => {
  if (problem) return t.skip(problem);
  await page.click('#step-tab-verify');
  await page.waitForSelector(step('verify'));
  // Jitter: the probe lying still; the capture stops itself (12 s, so that >= 10 s are tracked).
  await agents('probe', ',path=static');
  const jitter = captureSel('verify', 'jitter');
  await page.click(`${jitter} [data-action="start-capture"]`);
  await page.waitForSelector(`${jitter}[data-state="stopped"]`, { timeout: 30000 });
  await agents('wand', ',path=random');
  await record('verify', 'wand', async () => (await multiSeen('verify', 'wand')) >= 100, 'verification wand samples');
  // Touches: the probe rests on one point half of every 3 s: 11 touches in 33 s.
  await agents('touch');
  const touchStart = Date.now();
  await record('verify', 'touch', async () => Date.now() - touchStart > 34000, '34 s of touches', 60000);
  await page.click(`${jobSel('verify')} [data-action="solve"]`);
  await waitForJob('verify');
  const card = `${jobSel('verify')} .calib-card`;
  await page.waitForSelector(card);
  const text = await page.textContent(card);
  // Every test ran: the latency was measured, the jitter covered its 10 s.
  assert.doesNotMatch(text, /not run|too short/, `verification report: ${text}`);
  assert.match(text, /capture-to-pose latency: mean \d+\.\d ms, p95 \d+\.\d ms/, text);
  assert.match(text, /jitter at rest: RMS \d\.\d+ mm \(max \d\.\d+\) over 1\d\.\d s/, text);
  const jobId = JSON.parse(await page.evaluate(() => localStorage.getItem('station.setup.jobs'))).verify.job;
  const job = (await api(`/api/calibration/jobs/${jobId}`)).body;
  assert.deepEqual(job.result.tests.map((x) => [x.name, x.run]), [['jitter', true], ['wand_length', true], ['repeatability', true], ['latency', true]], JSON.stringify(job.result));
  console.log(`verification report (${job.card.pass ? 'PASS' : 'FAIL'}): ${job.card.summary.join(' | ')}`);
  const latency = job.result.tests.find((x) => x.name === 'latency');
  // Loopback agents rendering and segmenting 1920x1080 at 15 fps: 40-100 ms
  // p95 on a loaded 2-core machine, against a bound of one measured frame
  // period + 25 ms (91.7 ms; the report may fail under heavy load).
  // Positive and under a second: both ends on the server's clock. The
  // server's part is told apart and is a fraction of it.
  assert.ok(latency.p95_ms > 0 && latency.p95_ms < 1000, JSON.stringify(latency));
  assert.ok(Math.abs(latency.frame_period_ms - 1000 / 15) < 5, JSON.stringify(latency));
  assert.ok(latency.server_p95_ms >= 0 && latency.server_p95_ms < latency.p95_ms, JSON.stringify(latency));
  assert.equal(await page.getAttribute(card, 'data-pass'), String(job.card.pass));
  await page.locator(jobSel('verify')).scrollIntoViewIfNeeded();
  await shot('5-verify');
  // Accept keeps the report with the calibration in force: a history entry of its own.
  await page.click(`${jobSel('verify')} [data-action="accept"]`);
  await page.waitForSelector(`${jobSel('verify')}[data-state="accepted"]`, { timeout: 10000 });
  const history = (await api('/api/calibration/history')).body;
  assert.equal(history.entries[0].kind, 'verify');
  assert.equal(history.entries[0].card.pass, job.card.pass);
});

test('history lists the accepted steps and rolls back to the wand calibration', async (t) => {
  if (problem) return t.skip(problem);
  await page.click('#step-tab-history');
  await page.waitForSelector('#calibration-history tbody tr[data-entry]');
  const before = (await api('/api/calibration/history')).body;
  assert.deepEqual(before.entries.map((e) => e.kind).filter((k) => k !== 'intrinsics'), ['verify', 'pivot', 'frame', 'wand'].filter((k) => before.entries.some((e) => e.kind === k)));
  const wandEntry = before.entries.find((e) => e.kind === 'wand');
  assert.ok(wandEntry, 'no wand entry in the history');
  assert.notEqual(before.current, wandEntry.id);
  // The verification report is listed with its verdict; it puts nothing in force.
  const verifyEntry = before.entries.find((e) => e.kind === 'verify');
  assert.equal(await page.$(`button[data-action="rollback"][data-entry="${verifyEntry.id}"]`), null);
  assert.match(await page.textContent(`#calibration-history tr[data-entry="${verifyEntry.id}"]`), verifyEntry.card.pass ? /pass/ : /fail/);
  const rollback = `button[data-action="rollback"][data-entry="${wandEntry.id}"]`;
  await page.click(rollback);
  assert.match(await page.textContent(rollback), /again/);
  await shot('6-history');
  await page.click(rollback);
  await waitFor(async () => (await api('/api/calibration/history')).body.current === wandEntry.id, { what: 'the roll-back in force' });
  await page.waitForSelector(`#calibration-history tr.current[data-entry="${wandEntry.id}"]`, { timeout: 10000 });
});

test('a second capture while one records: the server\'s error shows next to the step', async (t) => {
  if (problem) return t.skip(problem);
  await page.click('#step-tab-wand');
  await page.waitForSelector(step('wand'));
  const other = await api('/api/captures', { method: 'POST', body: JSON.stringify({ kind: 'pivot', max_duration_s: 30 }) });
  assert.equal(other.status, 201, JSON.stringify(other.body));
  await page.click(`${captureSel('wand')} [data-action="start-capture"]`);
  await page.waitForSelector(`${captureSel('wand')} .setup-error:not(.hidden)`, { timeout: 10000 });
  const text = await page.textContent(`${captureSel('wand')} .setup-error`);
  assert.match(text, /Could not start the capture: .+\(409\)/, `error shown: ${text}`);
  await api(`/api/captures/${other.body.id}/stop`, { method: 'POST' });
  await sleep(200);
});
