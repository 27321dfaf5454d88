// Set-up with bad input, end to end (issue 13 "Bad input"): the real
// station-server running the demo rig's calibration, real pi-agent `sim:`
// processes rendering the set-up scenes, REST as the dashboard drives it.
// A wand capture seen by one camera only, a wand too short for the
// workspace, a frame whose labelling is ambiguous (a square: four
// rotations fit its distances), a board still over the upload limit: each
// is answered with an error naming the problem, and afterwards the
// calibration in force, the history and every file under DATA/calibration
// and DATA/intrinsics are as they were, with no partial file left in DATA.

import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import crypto from 'node:crypto';
import fs from 'node:fs';
import http from 'node:http';
import os from 'node:os';
import path from 'node:path';
import { Station, AGENT_TOKEN, repoRoot, waitFor, sleep } from './harness.mjs';
import { startScriptedAgents, encodePng } from './scripted-agent.mjs';
import { wandOf } from './setup-scenes.mjs';

const truthCalibration = JSON.parse(fs.readFileSync(path.join(repoRoot, 'data', 'demo', 'calibration.json'), 'utf8'));
const WAND_MM = 250;
let station, auth, workDir, before_;

async function api(method, pathname, body) {
  const headers = { Authorization: `Bearer ${auth}` };
  if (body !== undefined) headers['Content-Type'] = 'application/json';
  return station.json(pathname, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
}

async function agents(scene, extra = '', { config = null, cameras = ['left', 'right'] } = {}) {
  await station.stopAgents();
  station.startSimAgents(`scene=${scene},fps=15,clutter=0,decoys=0,noise=2${extra}`, { config, cameras });
  await waitFor(async () => {
    const r = await station.json('/api/cameras');
    return r.status === 200 && cameras.every((name) => r.body.some((c) => c.name === name && c.connected && c.fps > 3));
  }, { timeoutMs: 30000, what: `the ${scene} agents (${cameras.join(', ')}) streaming` });
}

async function capture(kind, seconds) {
  const started = await api('POST', '/api/captures', { kind });
  assert.equal(started.status, 201, JSON.stringify(started.body));
  await sleep(seconds * 1000);
  const stopped = await api('POST', `/api/captures/${started.body.id}/stop`);
  assert.equal(stopped.status, 200, JSON.stringify(stopped.body));
  return stopped.body;
}

/**
 * A solve that must not succeed: the request's refusal (4xx) or the job's
 * failure. Returns {status, error}; a failed job cannot be accepted.
 */
async function refusedSolve(request) {
  const r = await api('POST', '/api/calibration/solve', request);
  if (r.status !== 202) {
    assert.ok(r.status >= 400 && r.status < 500, `${request.kind}: ${r.status} ${JSON.stringify(r.body)}`);
    return { status: r.status, error: r.body.error };
  }
  const done = await waitFor(async () => {
    const j = await api('GET', `/api/calibration/jobs/${r.body.job}`);
    return j.body && j.body.state !== 'running' ? j.body : null;
  }, { timeoutMs: 120000, intervalMs: 300, what: `${request.kind} job` });
  assert.equal(done.state, 'failed', `${request.kind} should fail: ${JSON.stringify(done).slice(0, 400)}`);
  const accept = await api('POST', `/api/calibration/jobs/${r.body.job}/accept`);
  assert.ok(accept.status >= 400 && accept.status < 500, `accepting a failed job: ${accept.status} ${JSON.stringify(accept.body)}`);
  return { status: 'failed', error: done.error };
}

/** Every file under `dir` (relative path -> SHA-256), and any partial file anywhere under it. */
function filesOf(dir) {
  const out = {};
  const walk = (d) => {
    if (!fs.existsSync(d)) return;
    for (const e of fs.readdirSync(d, { withFileTypes: true })) {
      const p = path.join(d, e.name);
      if (e.isDirectory()) walk(p);
      else out[path.relative(dir, p)] = crypto.createHash('sha256').update(fs.readFileSync(p)).digest('hex');
    }
  };
  walk(dir);
  return out;
}

const partials = (dir) => Object.keys(filesOf(dir)).filter((f) => /\.(part|tmp)$|~$/.test(f));

/** What is in force and kept: the history, the cameras' calibration, the tool, the files. */
async function inForce() {
  const cameras = (await station.json('/api/cameras')).body.map((c) => ({ name: c.name, calibrated: c.calibrated, rms_px: c.rms_px, card: c.calibration_card }));
  return {
    history: (await api('GET', '/api/calibration/history')).body,
    intrinsics: (await api('GET', '/api/calibration/intrinsics')).body,
    cameras,
    tools: (await station.json('/api/tools')).body,
    calibrationFiles: filesOf(path.join(station.dataDir, 'calibration')),
    intrinsicsFiles: filesOf(path.join(station.dataDir, 'intrinsics')),
  };
}

before(async () => {
  workDir = fs.mkdtempSync(path.join(os.tmpdir(), 'station-bad-input-'));
  station = await new Station('setup-bad-input').start({ agents: false });
  const login = await station.json('/api/login', { method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify({ user: 'e2e-instructor', password: 'correct horse battery staple' }) });
  assert.equal(login.status, 200, JSON.stringify(login.body));
  auth = login.body.token;
  // The lenses kept for wand solves, as a technician loads them in step 1.
  for (const cam of truthCalibration.cameras) {
    const r = await api('PUT', `/api/cameras/${cam.name}/intrinsics`, { name: cam.name, width: cam.width, height: cam.height, K: cam.K, dist: cam.dist, rms_px: 0.1 });
    assert.equal(r.status, 200, JSON.stringify(r.body));
  }
  before_ = await inForce();
});

after(async () => {
  if (station) await station.stop();
  if (workDir) fs.rmSync(workDir, { recursive: true, force: true });
});

test('a wand capture with one camera only: the solve says so', { timeout: 120000 }, async () => {
  await agents('wand', ',path=random', { cameras: ['left'] });
  const wand = await capture('wand', 4);
  assert.deepEqual(Object.keys(wand.cameras), ['left'], JSON.stringify(wand.cameras));
  assert.equal(wand.samples_multi, 0, 'no instant is seen by two cameras');
  const { error } = await refusedSolve({ kind: 'wand', capture: wand.id, wand_length_mm: WAND_MM });
  assert.match(error, /one camera only \('left'\).*at least 2 cameras/, error);
});

test('a wand too short for the workspace: refused, naming the length and the workspace', { timeout: 120000 }, async () => {
  // A 40 mm wand (the sim: source renders none under 50 mm): scripted agents
  // project it, waved through the volume, into the demo cameras.
  await station.stopAgents();
  const scripted = startScriptedAgents({ port: station.port, token: AGENT_TOKEN, calibrationPath: station.calibration, scene: wandOf(40), noisePx: 0.2 });
  let wand;
  try {
    await waitFor(async () => (await station.json('/api/cameras')).body.filter((c) => c.connected && c.fps > 3).length === 2,
      { timeoutMs: 20000, what: 'both scripted agents streaming' });
    wand = await capture('wand', 4);
  } finally {
    scripted.stop();
  }
  assert.ok(wand.samples_multi > 10, JSON.stringify(wand));
  const { status, error } = await refusedSolve({ kind: 'wand', capture: wand.id, wand_length_mm: 40 });
  assert.equal(status, 422);
  assert.match(error, /"wand_length_mm": a 40(\.0)? mm wand is too short for the 500(\.0)? mm workspace \(at least 50(\.0)? mm/, error);
});

test('a frame whose labelling is ambiguous (a square): the solve says which labellings tie', { timeout: 120000 }, async () => {
  // A 150 mm square where the demo frame lies: its distances fit four rotations equally.
  const square = { points: [[195, -95], [345, -95], [345, 55], [195, 55]].map(([x, y], i) => ({ id: i + 1, xyz: [x, y, 30] })) };
  const file = path.join(workDir, 'square-frame.json');
  fs.writeFileSync(file, JSON.stringify(square));
  const markers = JSON.parse(fs.readFileSync(path.join(repoRoot, 'deploy', 'env', 'markers.json'), 'utf8'));
  const config = path.join(workDir, 'frame-markers.json');
  fs.writeFileSync(config, JSON.stringify({ ...markers, max_per_id: 16 }));
  await agents('frame', `,frame=${file}`, { config });
  const frame = await capture('frame', 3);
  for (const cam of ['left', 'right']) assert.ok(frame.cameras[cam]?.samples > 10, JSON.stringify(frame.cameras));
  const { error } = await refusedSolve({ kind: 'frame', capture: frame.id, frame: square });
  assert.match(error, /labelling is ambiguous: \d+ labellings match 4 points/, error);
});

test('a board still over the upload limit: refused with the size and the limit, nothing of it saved', { timeout: 60000 }, async () => {
  await agents('probe', ',path=static');
  const board = await api('POST', '/api/captures', { kind: 'board' });
  assert.equal(board.status, 201, JSON.stringify(board.body));
  // The server may answer before it has read the whole body (and then close):
  // the answer is taken as soon as it comes, as an agent's upload would.
  const padded = (bytes) => {
    // A PNG signature, then padding: the size is checked before the content.
    const body = Buffer.alloc(bytes, 0);
    Buffer.from([0x89, 0x50, 0x4e, 0x47, 0x0d, 0x0a, 0x1a, 0x0a]).copy(body);
    return body;
  };
  const upload = (body) => new Promise((resolve, reject) => {
    const bytes = body.length;
    let answered = false;
    const req = http.request(`${station.base}/api/captures/${board.body.id}/stills/left`, {
      method: 'POST', headers: { Authorization: `Bearer ${AGENT_TOKEN}`, 'Content-Type': 'image/png', 'Content-Length': bytes },
    }, (res) => {
      answered = true;
      let text = '';
      res.on('data', (d) => { text += d; });
      res.on('end', () => { let parsed = text; try { parsed = JSON.parse(text); } catch { /* keep the text */ } resolve({ status: res.statusCode, body: parsed }); });
    });
    req.on('error', (err) => { if (!answered) reject(err); });
    // The headers first (their Content-Length may already be refused), then the body.
    req.flushHeaders();
    setTimeout(() => { if (!answered) req.end(body); }, 500);
  });
  const limit = 16 << 20;   // CaptureServiceOptions::max_still_bytes, docs/setup.md
  // A real full-resolution still of the camera's size, over the 1 MiB of
  // ordinary requests (noise does not compress): accepted.
  const cam = truthCalibration.cameras[0];
  const noise = crypto.randomBytes(cam.width * cam.height);
  const still = encodePng(noise, cam.width, cam.height);
  assert.ok(still.length > (1 << 20) && still.length < limit, `${still.length} bytes`);
  let good, over, far, stopped;
  try {
    good = await upload(still);
    // Just over the still limit (within the HTTP layer's margin): the upload route answers.
    over = await upload(padded(limit + 1024));
    // Far over: refused as well (by the HTTP layer, from the Content-Length, before the body).
    far = await upload(padded(limit * 2));
  } finally {
    stopped = await api('POST', `/api/captures/${board.body.id}/stop`);
  }
  assert.equal(over.status, 413, JSON.stringify(over.body));
  assert.match(over.body.error, new RegExp(`the still is ${limit + 1024} bytes, over the 16 MiB limit for one still`), over.body.error);
  assert.equal(far.status, 413, JSON.stringify(far.body));
  assert.match(String(far.body?.error ?? far.body), /too large|over the/i, JSON.stringify(far.body));
  assert.equal(good.status, 201, JSON.stringify(good.body));
  assert.equal(stopped.status, 200);
  // Only the good still was kept; nothing of the refused ones.
  assert.deepEqual(stopped.body.stills, { left: [good.body.still] }, JSON.stringify(stopped.body.stills));
  assert.deepEqual(Object.keys(filesOf(path.join(station.dataDir, 'captures', board.body.id))), [good.body.still], 'only the good still written');
});

test('after the bad input: the calibration in force, the history and the kept files unchanged', async () => {
  await station.stopAgents();
  const now = await inForce();
  assert.deepEqual(now.history, before_.history);
  assert.deepEqual(now.cameras, before_.cameras);
  assert.deepEqual(now.tools, before_.tools);
  assert.deepEqual(now.intrinsics, before_.intrinsics);
  assert.deepEqual(now.calibrationFiles, before_.calibrationFiles, 'DATA/calibration changed');
  assert.deepEqual(now.intrinsicsFiles, before_.intrinsicsFiles, 'DATA/intrinsics changed');
  assert.deepEqual(partials(station.dataDir), [], 'partial files left in DATA');
});
