// Unit tests of the web app's pure modules (no server, no browser):
// projection with P, quaternion rotation, the X-ray source of P, DICOM angle
// readout and orientation letters, tip speed from a path.

import { test } from 'node:test';
import assert from 'node:assert/strict';
import { project, composeP, rotate, sourceOf, toolInWorld, shaftWidthPx, angleReadout, orientationLetters, PROBE, setTools, toolFor, toolFromResource, loadTools, toolNames } from '../../web/js/geometry.js';
import { pathSeries, indexAt, metricsOf, stateOf } from '../../web/js/sessions.js';
import { referenceText, watchReference } from '../../web/js/reference.js';

const near = (a, b, tol = 1e-9, what = '') => assert.ok(Math.abs(a - b) <= tol, `${what} ${a} != ${b}`);

// A pinhole P = K [R | t] with a known centre.
function pinhole(f, cx, cy, R, centre) {
  const t = R.map((r) => -(r[0] * centre[0] + r[1] * centre[1] + r[2] * centre[2]));
  const K = [[f, 0, cx], [0, f, cy], [0, 0, 1]];
  return K.map((k) => [0, 1, 2, 3].map((j) => k.reduce((s, kv, i) => s + kv * (j < 3 ? R[i][j] : t[i]), 0)));
}

test('project: dehomogenised P·[x,1]; principal point for the optical axis; null behind', () => {
  const P = pinhole(1000, 255.5, 255.5, [[1, 0, 0], [0, 1, 0], [0, 0, 1]], [10, 20, -500]);
  const p = project(P, [10, 20, 0]);
  near(p[0], 255.5); near(p[1], 255.5);
  const q = project(P, [20, 20, 0]);
  near(q[0], 255.5 + 1000 * 10 / 500, 1e-9, 'u');
  assert.equal(project(P, [10, 20, -600]), null);
});

// The reference tool: P * views_from_world projects a point of today's world
// where P projects the same point moved back into the solve-time world.
test('composeP: P * M projects x where P projects M x', () => {
  const P = pinhole(1100, 250, 260, [[1, 0, 0], [0, 0, -1], [0, 1, 0]], [5, -700, 30]);
  const c = Math.cos(0.2), s = Math.sin(0.2);
  const M = [[c, -s, 0, 12], [s, c, 0, -7], [0, 0, 1, 3], [0, 0, 0, 1]];
  const x = [20, 10, -15];
  const mx = [0, 1, 2].map((i) => M[i][0] * x[0] + M[i][1] * x[1] + M[i][2] * x[2] + M[i][3]);
  const a = project(composeP(P, M), x);
  const b = project(P, mx);
  near(a[0], b[0], 1e-9, 'u'); near(a[1], b[1], 1e-9, 'v');
  // The identity leaves P as it is.
  const I = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]];
  assert.deepEqual(composeP(P, I), P);
});

test('watchReference: each message reported, "reference not seen" words, stop detaches', () => {
  const live = new EventTarget();
  const seen = [];
  const stop = watchReference(live, (s) => seen.push(s));
  const M = [[1, 0, 0, 5], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]];
  live.dispatchEvent(new CustomEvent('reference', { detail: { type: 'reference', tool: 'reference', state: 'tracking', views_from_world: M } }));
  live.dispatchEvent(new CustomEvent('reference', { detail: { type: 'reference', tool: 'reference', state: 'not_seen', views_from_world: M } }));
  assert.equal(seen.length, 2);
  assert.equal(seen[0].state, 'tracking');
  assert.deepEqual(seen[0].viewsFromWorld, M);
  assert.equal(seen[1].state, 'not_seen');
  assert.match(referenceText(seen[1].state), /reference not seen/);
  assert.equal(referenceText('tracking'), '');
  stop();
  live.dispatchEvent(new CustomEvent('reference', { detail: { state: 'tracking' } }));
  assert.equal(seen.length, 2);
});

test('sourceOf recovers the camera centre of P', () => {
  const c = Math.cos(0.3), s = Math.sin(0.3);
  const P = pinhole(1200, 300, 200, [[c, 0, s], [0, 1, 0], [-s, 0, c]], [12, -34, 56]);
  const src = sourceOf(P);
  near(src[0], 12, 1e-6); near(src[1], -34, 1e-6); near(src[2], 56, 1e-6);
});

test('rotate: quaternion [w,x,y,z] rotation, 90 degrees about z maps x to y', () => {
  const h = Math.SQRT1_2;
  const v = rotate([h, 0, 0, h], [1, 0, 0]);
  near(v[0], 0, 1e-12); near(v[1], 1, 1e-12); near(v[2], 0, 1e-12);
});

test('toolInWorld: the fallback probe runs from the tip through marker 1, drawn 2.5 times as far', () => {
  setTools({ tools: [] });
  const tool = toolInWorld({ visible: true, tip: [1, 2, 3], rotation: [1, 0, 0, 0] });
  assert.deepEqual(tool.tip, [1, 2, 3]);
  assert.equal(tool.tool, PROBE);
  near(tool.end[0], 1, 1e-9); near(tool.end[1], 2 + 2.5 * 126.617, 1e-9); near(tool.end[2], 3 + 2.5 * 16.553, 1e-9);
  assert.equal(toolInWorld({ visible: false }), null);
});

test('toolFromResource / setTools: the shape of GET /api/tools is what the drawing uses', () => {
  // A made-up 120 mm hook along -x with a 2.5 mm shaft: nothing like PROBE, so a hard-coded probe fails here.
  const hook = { name: 'hook', tip: [5, 0, 0], material: 'steel',
    markers: [{ id: 7, xyz: [-60, 10, 0] }, { id: 8, xyz: [-90, 20, 0] }, { id: 9, xyz: [-90, -20, 0] }],
    shaft: { axis: [-2, 0, 0], length_mm: 120, diameter_mm: 2.5 } };
  const other = { name: 'scope', tip: [0, 0, 0], markers: [{ id: 1, xyz: [0, 50, 0] }] };
  assert.equal(setTools({ tools: [hook, { name: 'broken' }, other] }), 2);
  const t = toolFor('hook');
  assert.equal(t.name, 'hook');
  assert.equal(t.shaftDiameterMm, 2.5);
  assert.equal(t.shaftLengthMm, 120);
  assert.equal(t.shaftMarkerId, 7);
  assert.equal(toolFor('unknown'), PROBE, 'a pose of a tool the server did not list falls back to PROBE');
  assert.equal(toolFor(undefined), t, 'a pose without a tool name takes the first tool');
  setTools({ tools: [hook] });
  assert.equal(toolFor('probe'), toolFor('hook'), 'with one tool in force, every pose is drawn with it');
  // Rotation of 90 degrees about z: tool -x becomes world -y.
  const s = Math.SQRT1_2;
  const w = toolInWorld({ visible: true, tool: 'hook', tip: [10, 20, 30], rotation: [s, 0, 0, s] });
  near(w.axis[0], 0, 1e-9); near(w.axis[1], -1, 1e-9); near(w.axis[2], 0, 1e-9);
  near(w.end[0], 10, 1e-9); near(w.end[1], 20 - 120, 1e-9); near(w.end[2], 30, 1e-9);
  // Without a rotation: towards the shaft marker (id 7) among the triangulated markers.
  const m = toolInWorld({ visible: true, tool: 'hook', tip: [0, 0, 0], marker_ids: [9, 7], markers: [[0, 0, 90], [0, 60, 0]] });
  near(m.axis[1], 1, 1e-9);
  // No shaft in the resource: the axis runs to the nearest marker, drawn 2.5 times its distance.
  setTools({ tools: [{ name: 'probe', tip: [0, 0, 0], markers: PROBE.markers }] });
  const p = toolFor('probe');
  assert.equal(p.fallback, false);
  near(p.shaftLengthMm, PROBE.shaftLengthMm, 1e-9);
  near(p.shaftDiameterMm, 4, 1e-12);
  setTools({ tools: [] });
});

test('several tools: each pose is drawn with the definition its `tool` names, in the server order', () => {
  // Two tools on the same colour ids (spec section 6) with different shafts.
  const probe = { name: 'probe', tip: [0, 0, 0], markers: PROBE.markers.map((m) => ({ id: m.id, xyz: m.xyz })),
    shaft: { axis: [0, 1, 0], length_mm: 200, diameter_mm: 2 } };
  const scope = { name: 'scope', tip: [0, 0, 0], markers: [{ id: 1, xyz: [0, 95, 12] }, { id: 2, xyz: [38, 118, 12] }, { id: 3, xyz: [-34, 150, 12] }],
    shaft: { axis: [1, 0, 0], length_mm: 95, diameter_mm: 6 } };
  assert.equal(setTools({ tools: [probe, scope] }), 2);
  assert.deepEqual(toolNames(), ['probe', 'scope']);
  const pose = (tool) => ({ visible: true, tool, tip: [0, 0, 500], rotation: [1, 0, 0, 0] });
  const p = toolInWorld(pose('probe'));
  const c = toolInWorld(pose('scope'));
  assert.equal(p.tool.name, 'probe');
  assert.equal(c.tool.name, 'scope');
  near(p.end[1], 200, 1e-9); near(p.end[0], 0, 1e-9);
  near(c.end[0], 95, 1e-9); near(c.end[1], 0, 1e-9);
  // A camera 1000 mm away along -z (f = 1000 px): the shaft widths are the diameters at 1500 mm.
  const P = [[1000, 0, 0, 0], [0, 1000, 0, 0], [0, 0, 1, 1000]];
  near(shaftWidthPx(P, p.tip, p.axis, p.tool.shaftDiameterMm), 2 * 1000 / 1500, 1e-6);
  near(shaftWidthPx(P, c.tip, c.axis, c.tool.shaftDiameterMm), 6 * 1000 / 1500, 1e-6);
  setTools({ tools: [] });
  assert.deepEqual(toolNames(), []);
});

test('loadTools: a failing route keeps PROBE', async () => {
  assert.equal(await loadTools(async () => ({ ok: false, status: 404 })), 0);
  assert.equal(toolFor('probe'), PROBE);
  assert.equal(await loadTools(async () => { throw new Error('offline'); }), 0);
  assert.equal(await loadTools(async () => ({ ok: true, json: async () => ({ tools: [{ name: 'probe', tip: [0, 0, 1] }] }) })), 1);
  assert.deepEqual(toolFor('probe').tip, [0, 0, 1]);
  setTools({ tools: [] });
});

test('shaftWidthPx: a 4 mm shaft 500 mm from a f=1000 px camera is 8 px wide', () => {
  const P = pinhole(1000, 255.5, 255.5, [[1, 0, 0], [0, 1, 0], [0, 0, 1]], [0, 0, -500]);
  near(shaftWidthPx(P, [0, 0, 0], [0, 1, 0], 4), 8, 1e-6);
});

test('angle readout in DICOM terms', () => {
  assert.equal(angleReadout({ orbital: 30, angular: 10 }), 'LAO 30°  CRA 10°');
  assert.equal(angleReadout({ orbital: -45, angular: -20 }), 'RAO 45°  CAU 20°');
  assert.equal(angleReadout({ orbital: 0, angular: 0 }), 'LAO 0°  CRA 0°');
});

test('orientation letters: AP has R on the left and H at the top; lateral (LAO 90) A on the left', () => {
  assert.deepEqual(orientationLetters({ orbital: 0, angular: 0 }), { left: 'R', right: 'L', top: 'H', bottom: 'F' });
  const lat = orientationLetters({ orbital: 90, angular: 0 });
  assert.equal(lat.left, 'A'); assert.equal(lat.right, 'P'); assert.equal(lat.top, 'H');
  const lao45 = orientationLetters({ orbital: 45, angular: 0 });
  assert.equal(lao45.left, 'RA'); assert.equal(lao45.right, 'LP');
});

test('pathSeries: speed of a straight line at 100 mm/s', () => {
  const samples = Array.from({ length: 60 }, (_, i) => ({ t_us: 1e15 + i * 10000, tip: [i, 0, 0], rotation: [1, 0, 0, 0] }));
  const s = pathSeries(samples.reverse());
  assert.equal(s.t.length, 60);
  near(s.t[59], 0.59, 1e-9);
  for (const v of s.speed) near(v, 100, 1e-6, 'speed');
  assert.equal(indexAt(s.t, 0.255), 25);
  assert.equal(indexAt(s.t, -1), 0);
  assert.equal(indexAt(s.t, 99), 59);
});

test('metricsOf reads metrics at the top level or under "metrics"', () => {
  const m = metricsOf({ id: 1, metrics: { duration_s: 12.5, path_length_mm: 340, shots: 4 }, exposure_s: 2 });
  assert.equal(m.duration, 12.5); assert.equal(m.pathLength, 340); assert.equal(m.shots, 4); assert.equal(m.exposure, 2);
  assert.equal(metricsOf({ started_us: 1e6, stopped_us: 4e6 }).duration, 3);
  assert.equal(stateOf({ state: 'recording' }), 'running');
  assert.equal(stateOf({ started_us: 1, stopped_us: 2 }), 'stopped');
  assert.equal(stateOf({ state: 'stopping', started_us: 1, stopped_us: 2 }), 'stopping');
  assert.equal(stateOf({ state: 'stopped' }), 'stopped');
});

test('describeNotVisible: per-camera marker counts and advice in plain words, the server\'s reason kept', async () => {
  const { describeNotVisible } = await import('../../web/js/live.js');
  assert.equal(describeNotVisible({ visible: true }), null);
  const d = describeNotVisible({ visible: false, reason: 'marker 3 seen by one camera only', markers_seen: { right: 2, left: 4 } }, 4);
  assert.equal(d.counts, 'left camera sees 4 of 4 markers · right camera sees 2 of 4 markers');
  assert.match(d.advice, /towards the right camera/);
  assert.equal(d.reason, 'marker 3 seen by one camera only');
  assert.match(describeNotVisible({ visible: false, markers_seen: { left: 0, right: 0 } }).advice, /into the cameras/);
  // All markers seen but a gate refused the pose: no advice about turning, the reason says it.
  const gate = describeNotVisible({ visible: false, reason: 'fit RMS 1.8 mm over the 1.0 mm gate', markers_seen: { left: 4, right: 4 } });
  assert.equal(gate.advice, '');
  // A camera's frame missed the instant: about its agent, not about turning the tool.
  const late = describeNotVisible({ visible: false, reason: 'no frame from camera right for this instant', markers_seen: { left: 4, right: 0 } });
  assert.match(late.advice, /right camera.s frame came too late/);
  assert.doesNotMatch(late.advice, /Turn/);
  // An older server: no fields at all.
  assert.deepEqual(describeNotVisible({ visible: false }), { reason: '', seen: [], counts: '', advice: '' });
});

test('resumeStep: a recording capture\'s step, else the first step not accepted', async () => {
  const { resumeStep } = await import('../../web/js/dash-setup.js');
  assert.equal(resumeStep([], []), 'intrinsics');
  assert.equal(resumeStep([{ kind: 'pivot', state: 'recording' }], []), 'tool');
  assert.equal(resumeStep([{ kind: 'wand', state: 'stopped' }], [{ kind: 'intrinsics' }]), 'wand');
  assert.equal(resumeStep([], [{ kind: 'wand' }]), 'frame', 'a wand calibration means the lenses were there');
  assert.equal(resumeStep([], [{ kind: 'verify' }, { kind: 'pivot' }, { kind: 'frame' }, { kind: 'wand' }]), 'history');
});
