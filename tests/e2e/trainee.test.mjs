// Trainee view against the real station-server with two simulated agents:
// fluoro image shown, tool moving, drawn where the view's P puts the tip,
// view switching by button and key, the not-visible warning when agents stop.

import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { Station, launchBrowser, screenshot, waitFor, sleep } from './harness.mjs';

let station, browser, page, views = [];
const viewsProblem = () => (views.length ? null : 'GET /api/views has no views on this server (CT views not merged or no CT loaded)');

before(async () => {
  station = await new Station('trainee').start();
  await station.waitForVisiblePoses();
  views = await station.views();
  browser = await launchBrowser({ width: 1920, height: 1080 });
  page = browser.page;
  await page.goto(`${station.base}/`);
  await page.waitForSelector('body[data-ready="true"]', { timeout: 15000 });
});

after(async () => {
  if (browser) {
    assert.deepEqual(browser.errors, [], `page errors: ${browser.errors.join('; ')}`);
    await browser.close();
  }
  if (station) await station.stop();
});

test('shows the fluoroscopy image of the first view', async (t) => {
  if (viewsProblem()) return t.skip(viewsProblem());
  const first = views[0];
  await page.waitForSelector(`canvas#fluoro[data-image-loaded="${first.id}"]`, { timeout: 30000 });
  const image = await fetch(`${station.base}/api/views/${first.id}/image.jpg`);
  assert.equal(image.status, 200);
  assert.match(image.headers.get('content-type') || '', /jpeg/);
  // The canvas shows an image, not a flat fill: its grey levels vary.
  const spread = await page.evaluate(() => {
    const c = document.querySelector('#fluoro');
    const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
    let lo = 255, hi = 0;
    for (let i = 0; i < d.length; i += 4 * 97) { lo = Math.min(lo, d[i]); hi = Math.max(hi, d[i]); }
    return hi - lo;
  });
  assert.ok(spread > 40, `image grey levels span only ${spread}`);
  assert.equal(await page.textContent('#view-name'), first.label || first.id);
  assert.match(await page.textContent('#angles'), /^(LAO|RAO) \d+°\s+(CRA|CAU) \d+°$/);
  await screenshot(page, 'trainee-1080p');
});

test('the tool moves on the image', async (t) => {
  if (viewsProblem()) return t.skip(viewsProblem());
  const seen = new Set();
  const t0 = Date.now();
  while (Date.now() - t0 < 3000 && seen.size < 5) {
    const px = await page.getAttribute('#fluoro', 'data-tip-px');
    if (px) seen.add(px);
    await sleep(150);
  }
  assert.ok(seen.size >= 3, `tip pixel took ${seen.size} distinct values in 3 s: ${[...seen].join(' | ')}`);
  // The banner may flash for one 10 Hz check after an instant with one
  // camera's frame only (see the shot test below); it must not stay.
  await page.waitForSelector('#not-visible', { state: 'hidden', timeout: 2000 });
  const rate = await page.textContent('#st-rate');
  assert.match(rate, /^[1-9]\d* poses\/s$/);
});

test('the tool is drawn where the view P puts the tip (within 1.5 px)', async (t) => {
  if (viewsProblem()) return t.skip(viewsProblem());
  const client = station.liveClient();
  try {
    await waitFor(() => client.poses.length > 5, { what: 'poses on our own /ws/live client' });
    let checked = 0;
    for (let attempt = 0; attempt < 40 && checked < 5; attempt++) {
      // Read the drawn tip and the pixel under it in one synchronous step.
      const drawn = await page.evaluate(() => {
        const c = document.querySelector('#fluoro');
        if (!c.dataset.tipPx) return null;
        const [u, v] = c.dataset.tipPx.split(',').map(Number);
        const x = Math.round(u + 0.5 - 0.5), y = Math.round(v + 0.5 - 0.5);
        const inside = x >= 0 && y >= 0 && x < c.width && y < c.height;
        const px = inside ? Array.from(c.getContext('2d').getImageData(x, y, 1, 1).data) : null;
        return { u, v, t_us: c.dataset.tipTUs, view: c.dataset.view, px, inside };
      });
      const pose = drawn && client.byTime.get(drawn.t_us);
      if (!pose || !pose.visible) { await sleep(100); continue; }
      const view = views.find((v) => v.id === drawn.view);
      const P = view.P;
      const x = [...pose.tip, 1];
      const h = P.map((row) => row.reduce((s, p, k) => s + p * x[k], 0));
      const u = h[0] / h[2], v = h[1] / h[2];
      const err = Math.hypot(u - drawn.u, v - drawn.v);
      assert.ok(err <= 1.5, `drawn tip (${drawn.u}, ${drawn.v}) is ${err.toFixed(2)} px from P·tip (${u.toFixed(2)}, ${v.toFixed(2)})`);
      if (drawn.inside) {
        assert.ok(drawn.px[0] < 60 && drawn.px[1] < 60 && drawn.px[2] < 60, `pixel under the drawn tip is not the dark tool: rgba(${drawn.px})`);
      }
      checked++;
      await sleep(120);
    }
    assert.ok(checked >= 3, `only ${checked} drawn poses could be matched with our client's poses`);
  } finally {
    client.close();
  }
});

test('view switching by button and by number key', async (t) => {
  if (views.length < 2) return t.skip(viewsProblem() || 'the server has a single view');
  const second = views[1];
  await page.click(`.view-button[data-view="${second.id}"]`);
  await page.waitForSelector(`canvas#fluoro[data-view="${second.id}"][data-image-loaded="${second.id}"]`, { timeout: 10000 });
  assert.equal(await page.textContent('#view-name'), second.label || second.id);
  assert.ok(await page.$eval(`.view-button[data-view="${second.id}"]`, (b) => b.classList.contains('active')));
  await screenshot(page, 'trainee-view-button');
  const third = views[2] || views[0];
  const key = String(views.indexOf(third) + 1);
  await page.keyboard.press(key);
  await page.waitForSelector(`canvas#fluoro[data-view="${third.id}"][data-image-loaded="${third.id}"]`, { timeout: 10000 });
  assert.equal(await page.textContent('#view-name'), third.label || third.id);
  // The tip follows the new view's P.
  await waitFor(() => page.getAttribute('#fluoro', 'data-tip-px'), { what: 'tool drawn in the new view' });
  await screenshot(page, `trainee-view-key-${key}`);
  await page.keyboard.press('1');
  await page.waitForSelector(`canvas#fluoro[data-view="${views[0].id}"]`);
});

test('realistic mode: the pedal takes a shot and the image holds', async (t) => {
  if (viewsProblem()) return t.skip(viewsProblem());
  await page.goto(`${station.base}/?mode=realistic`);
  await page.waitForSelector('body[data-ready="true"][data-mode="realistic"]');
  assert.equal(await page.getAttribute('#fluoro', 'data-tip-px'), null, 'no tool before the first shot');
  // A shot holds the tools as the last poses saw them. Press only once the
  // page's live socket has delivered a visible pose; even so the tool can be
  // lost between the page's last 10 Hz check and the key (now and then an
  // instant has one camera's frame only, the other's late: 3 of 1800 poses
  // in a minute idle, 17 of 1187 beside the browser suite). Such a shot
  // rightly holds no tool (its held poses are empty), so shoot again, at
  // most 5 times; every shot counts, and a shot that saw a tool must draw it.
  let shots = 0, held = null;
  while (!held && shots < 5) {
    await page.waitForSelector('body[data-tool-visible="true"]');
    await page.keyboard.down('Space');
    await sleep(300);
    await page.keyboard.up('Space');
    shots += 1;
    assert.equal(await page.getAttribute('#shots', 'data-count'), String(shots));
    const sawTool = await page.evaluate(() => window.station.state.heldPoses.length > 0);
    if (sawTool) held = await waitFor(() => page.getAttribute('#fluoro', 'data-tip-px'), { what: 'tool after the shot' });
  }
  assert.ok(held, `none of ${shots} shots saw the tool`);
  await sleep(600);
  assert.equal(await page.getAttribute('#fluoro', 'data-tip-px'), held, 'the held image changed without a shot');
  assert.notEqual(await page.textContent('#exposure'), '0.0 s');
  await page.click('#shot-button');
  assert.equal(await page.getAttribute('#shots', 'data-count'), String(shots + 1));
  await screenshot(page, 'trainee-realistic');
  await page.goto(`${station.base}/`);
  await page.waitForSelector('body[data-ready="true"][data-mode="live"]');
});

test('? lists the keyboard shortcuts', async () => {
  await page.keyboard.press('?');
  await page.waitForSelector('#shortcuts:not(.hidden)');
  assert.match(await page.textContent('#shortcuts'), /select C-arm view/);
  await screenshot(page, 'trainee-shortcuts');
  await page.keyboard.press('Escape');
  await page.waitForSelector('#shortcuts.hidden', { state: 'attached' });
});

test('tablet layouts keep the square image on screen', async () => {
  for (const [w, h] of [[1024, 768], [768, 1024]]) {
    await page.setViewportSize({ width: w, height: h });
    await sleep(300);
    const box = await page.$eval('#screen', (e) => { const r = e.getBoundingClientRect(); return { x: r.x, y: r.y, w: r.width, h: r.height }; });
    assert.ok(Math.abs(box.w - box.h) < 2, `screen not square at ${w}x${h}`);
    assert.ok(box.x >= 0 && box.y >= 0 && box.x + box.w <= w && box.y + box.h <= h, `screen off-page at ${w}x${h}`);
    assert.ok(box.w >= Math.min(w, h) * 0.7, `screen only ${box.w}px at ${w}x${h}`);
    await screenshot(page, `trainee-tablet-${w}x${h}`);
  }
  await page.setViewportSize({ width: 1920, height: 1080 });
});

test('"tool not seen by cameras" when the agents stop', async () => {
  await page.waitForSelector('#not-visible', { state: 'hidden' });
  await station.stopAgents();
  await page.waitForSelector('#not-visible', { state: 'visible', timeout: 5000 });
  assert.equal(await page.textContent('#not-visible-title'), 'tool not seen by cameras');
  await waitFor(async () => (await page.getAttribute('#fluoro', 'data-tip-px')) === null, { timeoutMs: 3000, what: 'the frozen tool to disappear' });
  // The cameras go stale / disconnected in the status strip.
  await page.waitForSelector('#stale:not(.hidden)', { timeout: 8000 });
  await screenshot(page, 'trainee-not-visible');
});
