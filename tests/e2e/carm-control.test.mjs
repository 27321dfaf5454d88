// Unit tests of web/js/carm.js's pure parts (no server, no browser): C-arm
// travel limits, drag and key steps, the render.json URL, latest-wins
// request coalescing, and the beam angle the target views are scored with.

import { test } from 'node:test';
import assert from 'node:assert/strict';
import { clampAngles, dragAngles, keyAngles, renderJsonUrl, Coalescer, beamAngleDeg, sameAngles, LIMITS } from '../../web/js/carm.js';

const near = (a, b, tol, what = '') => assert.ok(Math.abs(a - b) <= tol, `${what} ${a} != ${b}`);

test('clampAngles keeps the C-arm within its travel, at the server\'s 0.1 degree steps', () => {
  assert.deepEqual(clampAngles({ orbital: 123, angular: -60 }), { orbital: LIMITS.orbital[1], angular: LIMITS.angular[0] });
  assert.deepEqual(clampAngles({ orbital: 12.34, angular: -0.06 }), { orbital: 12.3, angular: -0.1 });
});

test('a drag turns 0.25 degree per px: right towards LAO, up towards cranial', () => {
  assert.deepEqual(dragAngles({ orbital: 10, angular: 0 }, 80, -40), { orbital: 30, angular: 10 });
  assert.deepEqual(dragAngles({ orbital: 0, angular: 0 }, -40, 20), { orbital: -10, angular: -5 });
  assert.deepEqual(dragAngles({ orbital: 80, angular: 0 }, 400, 0), { orbital: 90, angular: 0 });
});

test('arrow keys step 1 degree, 5 with Shift; other keys are no step', () => {
  const at = { orbital: 0, angular: 0 };
  assert.deepEqual(keyAngles(at, 'ArrowRight'), { orbital: 1, angular: 0 });
  assert.deepEqual(keyAngles(at, 'ArrowLeft', true), { orbital: -5, angular: 0 });
  assert.deepEqual(keyAngles(at, 'ArrowUp'), { orbital: 0, angular: 1 });
  assert.deepEqual(keyAngles(at, 'ArrowDown', true), { orbital: 0, angular: -5 });
  assert.equal(keyAngles(at, 'a'), null);
});

test('renderJsonUrl asks for the preview size or the server\'s default', () => {
  assert.equal(renderJsonUrl({ orbital: 12.5, angular: -3 }, 256), '/api/views/render.json?orbital=12.5&angular=-3&width=256&height=256');
  assert.equal(renderJsonUrl({ orbital: 0, angular: 40 }), '/api/views/render.json?orbital=0&angular=40');
});

test('Coalescer: one request in flight, the newest waiting position replaces older ones', async () => {
  const started = [], done = [];
  const releases = [];
  const c = new Coalescer((job) => { started.push(job); return new Promise((r) => releases.push(() => r(job * 10))); },
    (job, result) => done.push([job, result]));
  c.push(1); c.push(2); c.push(3); c.push(4);
  assert.deepEqual(started, [1]);
  releases.shift()();
  await new Promise((r) => setTimeout(r, 0));
  assert.deepEqual(started, [1, 4], 'positions 2 and 3 were overtaken before they started');
  releases.shift()();
  await new Promise((r) => setTimeout(r, 0));
  assert.deepEqual(done, [[1, 10], [4, 40]]);
  // A failed request reports null and the next one still runs.
  const failing = new Coalescer(() => Promise.reject(new Error('429')), (job, result) => done.push([job, result]));
  failing.push(5);
  await new Promise((r) => setTimeout(r, 0));
  assert.deepEqual(done[2], [5, null]);
});

test('beamAngleDeg matches the closed forms the server scores with', () => {
  near(beamAngleDeg({ orbital: 0, angular: 0 }, { orbital: 30, angular: 0 }), 30, 1e-9);
  near(beamAngleDeg({ orbital: 0, angular: -10 }, { orbital: 0, angular: 25 }), 35, 1e-9);
  const expected = (Math.acos(Math.cos((20 * Math.PI) / 180) * Math.cos((15 * Math.PI) / 180)) * 180) / Math.PI;
  near(beamAngleDeg({ orbital: 0, angular: 0 }, { orbital: 20, angular: 15 }), expected, 1e-9);
  near(beamAngleDeg({ orbital: 7, angular: 3 }, { orbital: 7, angular: 3 }), 0, 1e-9);
  assert.ok(sameAngles({ orbital: 1.04, angular: 0 }, { orbital: 1, angular: 0 }));
  assert.ok(!sameAngles({ orbital: 1.1, angular: 0 }, { orbital: 1, angular: 0 }));
});
