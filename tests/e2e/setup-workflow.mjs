// The whole set-up workflow over REST, as the dashboard drives it, against
// the real station-server started with no calibration (--setup) and real
// pi-agent processes rendering `sim:` set-up scenes of a rig whose truth the
// test knows (a data/demo calibration, the frame data/demo/frame.json):
// intrinsics loaded per camera, a wand wave, the world frame from 30+ stills
// of the frame (given to the solver measured to +-0.5 mm), the probe pivoted
// in a divot, all at 0.5 px centroid noise, then the probe moved through the
// workspace: its tip against the rendered truth (docs/calibration.md
// "Set-up workflow accuracy" says what is reached and why). Optionally the
// on-site verification and a rollback. Shared by setup-workflow.test.mjs
// (the 2-camera demo rig) and setup-workflow-4cam.test.mjs.

import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { Station, INSTRUCTOR, binary, repoRoot, waitFor, sleep } from './harness.mjs';

const truthFrame = JSON.parse(fs.readFileSync(path.join(repoRoot, 'data', 'demo', 'frame.json'), 'utf8'));
const truthTool = JSON.parse(fs.readFileSync(path.join(repoRoot, 'data', 'demo', 'tool.json'), 'utf8'));
const WAND_MM = 250;
// Issue 13 quotes its targets at 0.5 px centroid noise (the sim agents'
// centroid_noise; without it the rendering alone gives ~0.04 px).
// STATION_E2E_CENTROID_NOISE_PX changes it.
const CENTROID_NOISE_PX = Number(process.env.STATION_E2E_CENTROID_NOISE_PX ?? 0.5);
// One workflow run's state: the station, the instructor's token, the test's
// files, the rig's truth and camera names.
let station, auth, workDir, truthCalibration, cameraNames;
// Extra sim keys per scene for the rig under test (defineSetupWorkflowTest's `sim`).
let simExtra = {};
// Probe instants seen by >= 2 cameras each accuracy capture records at least.
let probeInstants = 120;
let minSpanMm = 150;   // the probe path's least extent along its widest axis

// A reproducible +-0.5 mm "calliper" error on each frame point: each
// coordinate off by a draw uniform in [-0.5, 0.5) mm (SD 0.29 mm), the
// natural reading of issue 13's "a frame known to +-0.5 mm" (an SD of
// 0.5 mm would be harsher).
function measuredFrame() {
  let seed = 7;
  const rand = () => { seed = (seed * 1103515245 + 12345) % 2147483648; return seed / 2147483648 - 0.5; };
  return { points: truthFrame.points.map((p) => ({ id: p.id, xyz: p.xyz.map((v) => v + rand()) })) };
}

async function api(method, pathname, body) {
  const headers = { Authorization: `Bearer ${auth}` };
  if (body !== undefined) headers['Content-Type'] = 'application/json';
  return station.json(pathname, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
}

async function agents(scene, extra = '', { config = null, noisePx = CENTROID_NOISE_PX } = {}) {
  await station.stopAgents();
  // Each scene's rendered truth per camera, beside the test's files (kept with STATION_E2E_KEEP_DATA).
  const gt = Object.fromEntries(cameraNames.map((c) => [c, path.join(workDir, `gt-${scene}-${c}-${Date.now()}.jsonl`)]));
  const keys = `scene=${scene},fps=15,clutter=0,decoys=0,noise=2,centroid_noise=${noisePx}${extra}${simExtra[scene] ?? ''}`;
  station.startSimAgents(keys, { config, gt, cameras: cameraNames });
  await waitFor(async () => {
    const r = await station.json('/api/cameras');
    // Streaming at all: 4 agents rendering the 12-marker frame on a busy
    // 2-core machine stay under 3 fps for a while; the captures wait for samples.
    return r.status === 200 && r.body.filter((c) => c.connected && c.fps > 1).length === cameraNames.length;
  }, { timeoutMs: 60000, what: `all ${cameraNames.length} ${scene} agents streaming` });
  return gt;
}

// The tool tip of each rendered frame of the gt files, by capture time plus
// `offsetUs`: the agents are genlocked, so every camera's file holds the
// same pose per frame slot, and their union covers frames one agent
// dropped (4 agents on 2 cores do).
function truthTips(gtPaths, offsetUs) {
  const tips = new Map();
  for (const gtPath of gtPaths) {
    for (const line of fs.readFileSync(gtPath, 'utf8').split('\n').filter(Boolean)) {
      const g = JSON.parse(line);
      const [w, x, y, z] = g.world_from_tool.rotation;
      const R = [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]];
      tips.set(g.capture_us + offsetUs, [0, 1, 2].map((i) => R[i][0] * truthTool.tip[0] + R[i][1] * truthTool.tip[1] + R[i][2] * truthTool.tip[2] + g.world_from_tool.t[i]));
    }
  }
  return tips;
}

// Records for `seconds`, and on past them (up to `maxSeconds`) until
// `minMulti` instants were seen by both cameras (on a busy 2-core machine
// the sim agents render fewer than their 15 fps) and `until()` holds.
async function capture(kind, seconds, label, { minMulti = 0, until = null, what = '', maxSeconds = 90 } = {}) {
  const started = await api('POST', '/api/captures', { kind, ...(label ? { label } : {}) });
  assert.equal(started.status, 201, JSON.stringify(started.body));
  await sleep(seconds * 1000);
  if (minMulti > 0 || until) {
    await waitFor(async () => (await api('GET', `/api/captures/${started.body.id}`)).body?.samples_multi >= minMulti && (!until || until()),
      { timeoutMs: (maxSeconds - seconds) * 1000, intervalMs: 500, what: `${minMulti} ${kind} instants seen by both cameras${what}` });
  }
  const stopped = await api('POST', `/api/captures/${started.body.id}/stop`);
  assert.equal(stopped.status, 200, JSON.stringify(stopped.body));
  return stopped.body;
}

async function solve(request) {
  const job = await api('POST', '/api/calibration/solve', request);
  assert.equal(job.status, 202, JSON.stringify(job.body));
  const done = await waitFor(async () => {
    const r = await api('GET', `/api/calibration/jobs/${job.body.job}`);
    return r.body && r.body.state !== 'running' ? r.body : null;
  }, { timeoutMs: 120000, intervalMs: 300, what: `${request.kind} job` });
  assert.equal(done.state, 'done', `${request.kind}: ${done.error} ${JSON.stringify(done.progress)}`);
  console.log(`${request.kind}: ${(done.card?.summary || []).join(' | ')}`);
  return done;
}

async function accept(job) {
  const r = await api('POST', `/api/calibration/jobs/${job.job}/accept`);
  assert.equal(r.status, 200, JSON.stringify(r.body));
  return r.body.entry;
}

// The eigenvector of the largest eigenvalue of a symmetric 4x4 matrix
// (cyclic Jacobi rotations; converges in a few sweeps at this size).
function largestEigenvector4(N) {
  const a = N.map((r) => r.slice());
  const v = [0, 1, 2, 3].map((i) => [0, 1, 2, 3].map((j) => (i === j ? 1 : 0)));
  for (let sweep = 0; sweep < 50; ++sweep) {
    let off = 0;
    for (let p = 0; p < 4; ++p) for (let q = p + 1; q < 4; ++q) off += a[p][q] * a[p][q];
    if (off < 1e-24) break;
    for (let p = 0; p < 4; ++p) {
      for (let q = p + 1; q < 4; ++q) {
        if (Math.abs(a[p][q]) < 1e-300) continue;
        const theta = (a[q][q] - a[p][p]) / (2 * a[p][q]);
        const t = Math.sign(theta || 1) / (Math.abs(theta) + Math.sqrt(theta * theta + 1));
        const c = 1 / Math.sqrt(t * t + 1), s = t * c;
        for (let k = 0; k < 4; ++k) {
          const akp = a[k][p], akq = a[k][q];
          a[k][p] = c * akp - s * akq; a[k][q] = s * akp + c * akq;
        }
        for (let k = 0; k < 4; ++k) {
          const apk = a[p][k], aqk = a[q][k];
          a[p][k] = c * apk - s * aqk; a[q][k] = s * apk + c * aqk;
        }
        for (let k = 0; k < 4; ++k) {
          const vkp = v[k][p], vkq = v[k][q];
          v[k][p] = c * vkp - s * vkq; v[k][q] = s * vkp + c * vkq;
        }
      }
    }
  }
  let best = 0;
  for (let i = 1; i < 4; ++i) if (a[i][i] > a[best][best]) best = i;
  return [0, 1, 2, 3].map((k) => v[k][best]);
}

// The tip errors after the rigid transform (6 dof, no scale) that best maps
// the measured tips onto the true ones (Horn 1987, "Closed-form solution of
// absolute orientation using unit quaternions", JOSA A 4(4), section 4):
// what the tip path shows once the world frame's convention is taken out,
// as the CT registration (fiducials touched with the same tracker) takes it.
export function rigidlyAlignedErrors(measured, truth) {
  const n = measured.length;
  const mean = (pts) => [0, 1, 2].map((i) => pts.reduce((s, p) => s + p[i], 0) / n);
  const cm = mean(measured), ct = mean(truth);
  const S = [0, 1, 2].map(() => [0, 0, 0]);
  for (let k = 0; k < n; ++k) {
    for (let i = 0; i < 3; ++i) for (let j = 0; j < 3; ++j) S[i][j] += (measured[k][i] - cm[i]) * (truth[k][j] - ct[j]);
  }
  const [[xx, xy, xz], [yx, yy, yz], [zx, zy, zz]] = S;
  const N = [
    [xx + yy + zz, yz - zy, zx - xz, xy - yx],
    [yz - zy, xx - yy - zz, xy + yx, zx + xz],
    [zx - xz, xy + yx, -xx + yy - zz, yz + zy],
    [xy - yx, zx + xz, yz + zy, -xx - yy + zz],
  ];
  const [w, x, y, z] = largestEigenvector4(N);
  const R = [
    [w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
    [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
    [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z],
  ];
  return measured.map((p, k) => {
    const q = [0, 1, 2].map((i) => R[i][0] * (p[0] - cm[0]) + R[i][1] * (p[1] - cm[1]) + R[i][2] * (p[2] - cm[2]) + ct[i]);
    return Math.hypot(...q.map((v, i) => v - truth[k][i]));
  });
}

function rmsOf(errors) {
  return Math.sqrt(errors.reduce((a, e) => a + e * e, 0) / errors.length);
}

// The probe moved through the workspace along a random path with
// `noisePx` centroid noise: each live pose's tip against the rendered truth
// of its frame (the sim agents are genlocked: both render one pose per frame
// slot). Recorded as a capture too, for bench/setup_error_budget.
async function probeAccuracy(noisePx) {
  const gt = await agents('probe', ',path=random', { noisePx });
  const live = station.liveClient();
  // The path's phase depends on the host's clock: 12 s of its slowest
  // (0.05 Hz) sines may stay within 95-120 mm on every axis, so it records
  // on until the live tips span the workspace as the bound below asks (a
  // technician moves the probe until it has), 5 mm to spare for the tip error.
  const spans = () => {
    const tips = live.poses.filter((q) => q.visible).map((q) => q.tip);
    const extent = [0, 1, 2].map((i) => Math.max(...tips.map((t) => t[i])) - Math.min(...tips.map((t) => t[i])));
    return tips.length > 0 && Math.max(...extent) >= minSpanMm + 5 && extent.filter((e) => e >= 55).length >= 2;
  };
  const recordStart = Date.now();
  await capture('verify', 12, `probe-${noisePx}px`, { minMulti: probeInstants, until: spans, what: ` and the tip spanning ${minSpanMm} mm` });
  const recordedS = (Date.now() - recordStart) / 1000;
  live.close();
  // The agents stamp frames on the host's monotonic clock and send them on
  // the server's (wall) clock: on one host the two differ by this.
  const wallMinusMonotonicUs = Date.now() * 1000 - Number(process.hrtime.bigint() / 1000n);
  await station.stopAgents();
  const truthByT = truthTips(Object.values(gt), wallMinusMonotonicUs);
  const errors = [], tips = [], measured = [];
  const visible = live.poses.filter((q) => q.visible);
  for (const p of visible) {
    // The nearest rendered instant (67 ms apart; the clocks agree to a few
    // ms, to tens with 4 agents on a busy 2-core machine).
    let truth = null, best = 30000;
    for (const [t, tip] of truthByT) if (Math.abs(t - p.t_us) < best) { best = Math.abs(t - p.t_us); truth = tip; }
    if (!truth) continue;
    errors.push(Math.hypot(...p.tip.map((v, i) => v - truth[i])));
    tips.push(truth);
    measured.push(p.tip);
  }
  assert.ok(errors.length >= 80, `matched ${errors.length} of ${visible.length} visible poses (${live.poses.length} in all) to the truth`);
  // Spread through the workspace, not one still pose: the truth tips' extent.
  const extent = [0, 1, 2].map((i) => Math.max(...tips.map((t) => t[i])) - Math.min(...tips.map((t) => t[i])));
  assert.ok(Math.max(...extent) >= minSpanMm && extent.filter((e) => e >= 50).length >= 2,
    `tip extent ${extent.map((e) => e.toFixed(0))} mm (at least ${minSpanMm} mm along one axis and 50 along two)`);
  const aligned = rigidlyAlignedErrors(measured, tips);
  const p95Of = (e) => e.slice().sort((a, b) => a - b)[Math.floor(0.95 * (e.length - 1))];
  const rms = rmsOf(errors), p95 = p95Of(errors);
  const alignedRms = rmsOf(aligned), alignedP95 = p95Of(aligned);
  console.log(`setup workflow, ${noisePx} px centroid noise (${recordedS.toFixed(0)} s recorded): tip RMS ${rms.toFixed(3)} mm, p95 ${p95.toFixed(3)} mm over ${errors.length} poses ` +
    `(${visible.length} of ${live.poses.length} visible), tip extent ${extent.map((e) => e.toFixed(0)).join(' x ')} mm; ` +
    `frame-independent (tip path rigidly aligned to the truth): RMS ${alignedRms.toFixed(3)} mm, p95 ${alignedP95.toFixed(3)} mm`);
  return { rms, p95, alignedRms, alignedP95, n: errors.length };
}

// Steps 1-4: intrinsics, wand, world frame, pivot, each solved and accepted.
async function calibrate() {
  // 0. No calibration: nothing is tracked, agents still connect.
  await agents('wand', ',path=random');
  const cams = (await station.json('/api/cameras')).body;
  assert.ok(cams.every((c) => c.calibrated === false), JSON.stringify(cams));

  // 1. Intrinsics: the technician loads each camera's .cam.json.
  for (const cam of truthCalibration.cameras) {
    const file = { name: cam.name, width: cam.width, height: cam.height, K: cam.K, dist: cam.dist, rms_px: 0.1 };
    const r = await api('PUT', `/api/cameras/${cam.name}/intrinsics`, file);
    assert.equal(r.status, 200, JSON.stringify(r.body));
  }

  // 2. Wand: wave, watch the coverage, solve, accept.
  // The random path leaves one camera's view often: 16 s gave 62-119
  // instants seen by both, so it records on until 150 are.
  const wand = await capture('wand', 16, undefined, { minMulti: 150, maxSeconds: 75 });
  assert.ok(wand.samples_multi >= 150, `wand samples seen by two or more cameras: ${wand.samples_multi}`);
  for (const cam of cameraNames) assert.ok(wand.cameras[cam].coverage > 0.1, JSON.stringify(wand.cameras[cam]));
  const wandJob = await solve({ kind: 'wand', capture: wand.id, wand_length_mm: WAND_MM });
  assert.ok(wandJob.card.pass, JSON.stringify(wandJob.card));
  await accept(wandJob);
  assert.ok((await station.json('/api/cameras')).body.every((c) => c.calibrated), 'cameras calibrated after the wand');

  // 3. World frame: 30+ stills of the frame, labelled by its distances.
  // The frame's 12 markers share one colour: the agents report every blob of it.
  const markers = JSON.parse(fs.readFileSync(path.join(repoRoot, 'deploy', 'env', 'markers.json'), 'utf8'));
  const frameConfig = path.join(workDir, 'frame-markers.json');
  fs.writeFileSync(frameConfig, JSON.stringify({ ...markers, max_per_id: 16 }));
  await agents('frame', `,frame=${path.join(repoRoot, 'data', 'demo', 'frame.json')}`, { config: frameConfig });
  const frame = await capture('frame', 3, undefined, { minMulti: 40 });
  const frameJob = await solve({ kind: 'frame', capture: frame.id, frame: measuredFrame() });
  await accept(frameJob);

  // 4. Tool: pivot in a divot.
  await agents('pivot');
  const pivot = await capture('pivot', 16);
  const pivotJob = await solve({ kind: 'pivot', capture: pivot.id });
  // The per-pose residual (the card's RMSE) is the tip's jitter at this
  // centroid noise (~2 mm per px with 2 cameras, 0.04 mm without added
  // noise); the tip itself is the mean of hundreds of poses.
  assert.ok(pivotJob.result.rmse_mm < 0.1 + 2.5 * CENTROID_NOISE_PX, JSON.stringify(pivotJob.card));
  await accept(pivotJob);
  const tools = (await station.json('/api/tools')).body.tools;
  const tipError = Math.hypot(...tools[0].tip.map((v, i) => v - truthTool.tip[i]));
  console.log(`pivot tip ${tipError.toFixed(3)} mm from the truth`);
  assert.ok(tipError < 0.2 + CENTROID_NOISE_PX, `pivot tip ${tools[0].tip} vs truth ${truthTool.tip}: ${tipError.toFixed(3)} mm`);
}

// 6. Verification on site, then 7. the history and one-click rollback to
// the wand-only calibration.
async function verifyAndRollBack() {
  await agents('probe', ',path=static');
  const jitter = await capture('verify', 10, 'jitter');
  await agents('wand', ',path=random');
  const wandCheck = await capture('verify', 8, 'wand');
  await agents('touch');
  const touch = await capture('verify', 33, 'touch');
  const verify = await solve({ kind: 'verify', captures: { jitter: jitter.id, wand: wandCheck.id, touch: touch.id }, wand_length_mm: WAND_MM });
  assert.ok(verify.result, JSON.stringify(verify));
  await station.stopAgents();

  const history = (await api('GET', '/api/calibration/history')).body;
  assert.ok(history.entries.length >= 3, JSON.stringify(history));
  const wandEntry = history.entries.find((e) => e.kind === 'wand');
  const back = await api('POST', '/api/calibration/rollback', { id: wandEntry.id });
  assert.equal(back.status, 200, JSON.stringify(back.body));
  assert.equal((await api('GET', '/api/calibration/history')).body.current, wandEntry.id);
}

/**
 * Defines the workflow's test on the rig `calibration` (a data/demo
 * calibration.json, the truth the sim agents render; all its cameras run).
 * Two readings of the tip error: absolute (each live tip against the
 * rendered truth, in the world the frame defines) and frame-independent
 * (the tip path first rigidly aligned to the truth's, 6 dof, no scale: the
 * world frame is a convention the CT registration, fiducials touched with
 * the same tracker, absorbs; what stays is the per-pose noise and the
 * part of the pivot's tip error that turns with the tool: the path holds
 * the shaft within ~35 deg of vertical, so most of a tip offset is a near
 * constant shift the alignment takes out too, as a registration touched in
 * similar attitudes would). Bounds (mm): targetMm (issue 13's), asserted on the
 * frame-independent reading of the calibration made at CENTROID_NOISE_PX
 * measured without added noise (the whole workflow's own error), and with
 * `targetAtNoise` also on the frame-independent reading at
 * CENTROID_NOISE_PX (the close hip rigs, whose per-pose floor is below the
 * targets; on the demo rigs it is above them, docs/calibration.md);
 * noisyMm and noisyAlignedMm (absolute and frame-independent tip RMS at
 * CENTROID_NOISE_PX; the latter replaced by targetMm with targetAtNoise),
 * calibrationMm (the absolute tip RMS without added noise). `verify`: also
 * steps 6 and 7. `sim`: extra sim keys per scene (`{ wand: ',key=value' }`)
 * for a rig the default scenes do not suit. `probeInstants`: the probe
 * captures' least number of instants seen by two or more cameras (more
 * poses: a tighter RMS where a bound sits close to it). `minSpanMm`: the
 * verification path's least extent along its widest axis (the probe spread
 * through the workspace, not held still).
 */
export function defineSetupWorkflowTest({ name, calibration, targetMm, targetAtNoise = false, noisyMm, noisyAlignedMm, calibrationMm, verify, sim = {}, probeInstants: instants = 120, minSpanMm: span = 150 }) {
  before(async () => {
    simExtra = sim;
    probeInstants = instants;
    minSpanMm = span;
    truthCalibration = JSON.parse(fs.readFileSync(calibration, 'utf8'));
    cameraNames = truthCalibration.cameras.map((c) => c.name);
    workDir = fs.mkdtempSync(path.join(os.tmpdir(), 'station-setup-e2e-'));
    // --raw: the tip accuracy of the poses, not the jitter filter's lag (docs/calibration.md);
    // STATION_E2E_FILTERED=1 checks the filtered poses instead.
    station = await new Station(name).start({ agents: false, setup: true, calibration, raw: !process.env.STATION_E2E_FILTERED });
    const login = await station.json('/api/login', { method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(INSTRUCTOR) });
    assert.equal(login.status, 200, JSON.stringify(login.body));
    auth = login.body.token;
  });

  after(async () => {
    if (station) await station.stop();
    if (workDir && process.env.STATION_E2E_KEEP_DATA) console.log(`kept the test's files in ${workDir}`);
    else if (workDir) fs.rmSync(workDir, { recursive: true, force: true });
  });

  test(`set-up from no calibration to a verified station, over REST (${path.basename(calibration)})`, { timeout: 600000 }, async () => {
    await calibrate();
    // 5. The probe moved through the workspace: at the centroid noise,
    // then without added noise (the calibration's own error, which the first
    // adds to the per-pose noise floor).
    if (CENTROID_NOISE_PX > 0) {
      const noisy = await probeAccuracy(CENTROID_NOISE_PX);
      assert.ok(noisy.rms <= noisyMm, `tip RMS ${noisy.rms.toFixed(3)} mm at ${CENTROID_NOISE_PX} px (bound ${noisyMm} mm; issue 13's target ${targetMm} mm)`);
      const alignedBound = targetAtNoise ? targetMm : noisyAlignedMm;
      assert.ok(noisy.alignedRms <= alignedBound, `frame-independent tip RMS ${noisy.alignedRms.toFixed(3)} mm at ${CENTROID_NOISE_PX} px ` +
        `(bound ${alignedBound} mm; issue 13's target ${targetMm} mm${targetAtNoise ? ', asserted here' : ''})`);
    }
    const clean = await probeAccuracy(0);
    const cleanBound = CENTROID_NOISE_PX > 0 ? calibrationMm : targetMm;
    assert.ok(clean.rms <= cleanBound, `tip RMS ${clean.rms.toFixed(3)} mm without added centroid noise (bound ${cleanBound} mm; issue 13's target ${targetMm} mm)`);
    // Issue 13's target, on the frame-independent reading (see above).
    assert.ok(clean.alignedRms <= targetMm, `frame-independent tip RMS ${clean.alignedRms.toFixed(3)} mm without added centroid noise, calibrated at ${CENTROID_NOISE_PX} px (issue 13's target ${targetMm} mm)`);
    if (verify) await verifyAndRollBack();
  });
}
