// The C-arm the trainee moves (issue 18), against the real station-server
// with two simulated agents: arrow keys and a drag move the C-arm off the
// presets, 256² previews while it moves and the full image when it stops,
// the tool drawn where the P that came with the image shown puts the tip;
// a session records the positions and scores a target view.

import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { Station, launchBrowser, screenshot, waitFor, sleep } from './harness.mjs';

let station, browser, page, client, views = [];
const viewsProblem = () => (views.length ? null : 'GET /api/views has no views on this server (no CT loaded)');

before(async () => {
  station = await new Station('carm').start();
  await station.waitForVisiblePoses();
  views = await station.views();
  client = station.liveClient();
  browser = await launchBrowser({ width: 1920, height: 1080 });
  page = browser.page;
  await page.goto(`${station.base}/`);
  await page.waitForSelector('body[data-ready="true"]', { timeout: 15000 });
  // Every image the trainee view shows off the presets, with the P it drew with.
  await page.evaluate(() => {
    window.shown = [];
    const f = window.station.fluoro;
    const show = f.showRendered.bind(f);
    f.showRendered = async (view) => {
      const ok = await show(view);
      if (ok) window.shown.push({ width: view.width, angles: view.angles, P: f.view.P });
      return ok;
    };
  });
});

after(async () => {
  client?.close();
  if (browser) {
    assert.deepEqual(browser.errors, [], `page errors: ${browser.errors.join('; ')}`);
    await browser.close();
  }
  if (station) await station.stop();
});

const renderJson = async (a, side = 0) => {
  const size = side ? `&width=${side}&height=${side}` : '';
  const r = await station.json(`/api/views/render.json?orbital=${a.orbital}&angular=${a.angular}${size}`);
  assert.equal(r.status, 200, JSON.stringify(r.body));
  return r.body;
};

const project = (P, x) => {
  const h = P.map((row) => row[0] * x[0] + row[1] * x[1] + row[2] * x[2] + row[3]);
  return [h[0] / h[2], h[1] / h[2]];
};

async function waitForFullImageAt(angles) {
  const selector = `canvas#fluoro[data-view="custom"][data-angles="${angles.orbital},${angles.angular}"][width="512"]`;
  await page.waitForSelector(selector, { timeout: 20000 });
}

// The drawn tip within 1.5 px of P·tip, P the server's for the position and
// size shown, of the same pose as our own /ws/live client saw it.
async function assertToolWhereItsPPutsIt(angles) {
  const P = (await renderJson(angles)).P;
  let checked = 0;
  for (let attempt = 0; attempt < 40 && checked < 3; attempt++) {
    const drawn = await page.evaluate(() => {
      const c = document.querySelector('#fluoro');
      if (!c.dataset.tipPx) return null;
      const [u, v] = c.dataset.tipPx.split(',').map(Number);
      return { u, v, t_us: c.dataset.tipTUs, angles: c.dataset.angles, width: c.width };
    });
    const pose = drawn && client.byTime.get(drawn.t_us);
    if (!pose || !pose.visible) { await sleep(100); continue; }
    assert.equal(drawn.angles, `${angles.orbital},${angles.angular}`);
    assert.equal(drawn.width, 512);
    const [u, v] = project(P, pose.tip);
    const err = Math.hypot(u - drawn.u, v - drawn.v);
    assert.ok(err <= 1.5, `drawn tip (${drawn.u}, ${drawn.v}) is ${err.toFixed(2)} px from P·tip (${u.toFixed(2)}, ${v.toFixed(2)})`);
    checked++;
    await sleep(120);
  }
  assert.ok(checked >= 3, `only ${checked} drawn poses could be matched with our client's poses`);
}

test('arrow keys move the C-arm off the presets; the tool is drawn with the new position\'s P', async (t) => {
  if (viewsProblem()) return t.skip(viewsProblem());
  await page.waitForSelector(`canvas#fluoro[data-image-loaded="${views[0].id}"]`, { timeout: 30000 });
  const start = views[0].angles;
  for (let i = 0; i < 2; i++) await page.keyboard.press('Shift+ArrowRight');
  for (let i = 0; i < 3; i++) await page.keyboard.press('ArrowUp');
  const at = { orbital: start.orbital + 10, angular: start.angular + 3 };
  await waitForFullImageAt(at);
  assert.equal(await page.textContent('#angles'), `LAO ${Math.abs(at.orbital)}°  ${at.angular >= 0 ? 'CRA' : 'CAU'} ${Math.abs(at.angular)}°`);
  assert.equal(await page.getAttribute('#fluoro', 'data-view'), 'custom');
  assert.equal(await page.$$eval('.view-button.active', (b) => b.length), 0, 'no preset is active off the presets');
  assert.equal(await page.inputValue('#carm-orbital'), String(at.orbital));
  assert.equal(await page.inputValue('#carm-angular'), String(at.angular));
  await assertToolWhereItsPPutsIt(at);
  await screenshot(page, 'carm-keys');
});

test('a drag shows 256² previews while moving and the full image on release, each with its own P', async (t) => {
  if (viewsProblem()) return t.skip(viewsProblem());
  const from = await page.evaluate(() => ({ ...window.station.carm.angles }));
  await page.evaluate(() => { window.shown = []; });
  const box = await page.locator('#screen').boundingBox();
  const cx = box.x + box.width / 2, cy = box.y + box.height / 2;
  await page.mouse.move(cx, cy);
  await page.mouse.down();
  for (let k = 1; k <= 10; k++) {
    await page.mouse.move(cx + 8 * k, cy - 4 * k);
    await sleep(80);
  }
  await page.mouse.up();
  // 80 px right, 40 px up at 0.25 degree per px: 20 degrees LAO, 10 cranial.
  const to = { orbital: from.orbital + 20, angular: from.angular + 10 };
  await waitForFullImageAt(to);
  const shown = await page.evaluate(() => window.shown);
  const previews = shown.filter((s) => s.width === 256);
  assert.ok(previews.length >= 1, `no 256² preview shown during the drag: ${JSON.stringify(shown.map((s) => [s.width, s.angles]))}`);
  const last = shown[shown.length - 1];
  assert.equal(last.width, 512);
  assert.deepEqual(last.angles, to);
  // Each image was drawn with the P the server gives for its own position and size.
  for (const s of [previews[0], previews[previews.length - 1], last]) {
    const expected = (await renderJson(s.angles, s.width === 256 ? 256 : 0)).P;
    const worst = Math.max(...expected.flat().map((p, i) => Math.abs(p - s.P.flat()[i]) / (Math.abs(p) + 1e-9)));
    assert.ok(worst < 1e-9, `P shown at ${JSON.stringify(s.angles)} ${s.width}² differs from render.json's by ${worst}`);
  }
  await assertToolWhereItsPPutsIt(to);
  await screenshot(page, 'carm-drag');
});

test('a session records C-arm positions and scores a target view', async (t) => {
  if (viewsProblem()) return t.skip(viewsProblem());
  const token = await station.instructorToken();
  if (!token) return t.skip('the test instructor cannot log in');
  const auth = { Authorization: `Bearer ${token}`, 'Content-Type': 'application/json' };
  const created = await station.json('/api/sessions', { method: 'POST', headers: auth, body: JSON.stringify({
    trainee: 'C-arm trainee', task: 'true AP of the hip', mode: 'live',
    target_views: [{ name: 'true AP of the hip', orbital: 0, angular: 0, tolerance_deg: 3 }] }) });
  assert.equal(created.status, 201, JSON.stringify(created.body));
  const id = created.body.id;
  assert.equal((await station.json(`/api/sessions/${id}/start`, { method: 'POST', headers: auth })).status, 200);
  await page.waitForSelector('#target-view:not(.hidden)', { timeout: 10000 });
  assert.match(await page.textContent('#target-view'), /true AP of the hip/);

  // To orbital 0, angular 1 by keys: 1 degree off the target, within 3.
  const at = await page.evaluate(() => ({ ...window.station.carm.angles }));
  if (at.orbital === 0 && at.angular === 1) { await page.keyboard.press('ArrowRight'); at.orbital += 1; }
  for (; at.orbital >= 5; at.orbital -= 5) await page.keyboard.press('Shift+ArrowLeft');
  for (; at.orbital > 0; at.orbital -= 1) await page.keyboard.press('ArrowLeft');
  for (; at.orbital < 0; at.orbital += 1) await page.keyboard.press('ArrowRight');
  for (; at.angular > 1; at.angular -= 1) await page.keyboard.press('ArrowDown');
  for (; at.angular < 1; at.angular += 1) await page.keyboard.press('ArrowUp');
  await waitForFullImageAt({ orbital: 0, angular: 1 });
  await page.waitForSelector('#target-view .hit', { timeout: 5000 });
  let last = null;
  await waitFor(async () => {
    last = (await station.json(`/api/sessions/${id}`, { headers: auth })).body;
    return last?.metrics?.view_changes >= 1;
  }, { what: 'the trainee view\'s position reaching the session', timeoutMs: 10000 }).catch((e) => {
    throw new Error(`${e.message}: state ${last?.state}, metrics ${JSON.stringify(last?.metrics)}`);
  });
  const stopped = await station.json(`/api/sessions/${id}/stop`, { method: 'POST', headers: auth });
  assert.equal(stopped.status, 200, JSON.stringify(stopped.body));
  const m = stopped.body.metrics;
  const target = m.target_views[0];
  assert.equal(target.achieved, true, JSON.stringify(m.target_views));
  assert.ok(Math.abs(target.error_deg - 1) < 0.01, `error ${target.error_deg} degrees, expected 1`);
  assert.deepEqual(target.shot, { orbital: 0, angular: 1 });
  assert.ok(target.shots >= 1 && target.shots <= m.shots, JSON.stringify({ target, shots: m.shots }));
  assert.ok(m.carm_positions >= 1 && m.non_preset_shots >= 1, JSON.stringify(m));
  const band = m.time_per_angle_band.find((b) => b.orbital === 0 && b.angular === 0);
  assert.ok(band && band.shots >= 1, `no shot in the AP band: ${JSON.stringify(m.time_per_angle_band)}`);
  assert.ok(m.time_per_view_s.custom > 0, JSON.stringify(m.time_per_view_s));
  await screenshot(page, 'carm-target');
});
