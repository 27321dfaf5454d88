// Realistic mode against the real station-server: a pedal shot shows the
// server's image with the tracked tool composited in as metal
// (GET /api/views/shot.jpg), dark along the tool's shaft where the view's P
// projects it, and the same as the view's plain image away from it.

import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { Station, launchBrowser, screenshot, waitFor } from './harness.mjs';
import { probePose } from './scripted-agent.mjs';

let station, browser, page, views = [];

before(async () => {
  // The probe held still (a moving tool would be a few mm on between the
  // browser's last pose and the server's at the shot).
  station = await new Station('shot').start({ agents: 'scripted', poseAt: (t, centre) => probePose(1.0, centre) });
  await station.waitForVisiblePoses();
  views = await station.views();
  browser = await launchBrowser({ width: 1280, height: 900 });
  page = browser.page;
});

after(async () => {
  if (browser) {
    assert.deepEqual(browser.errors, [], `page errors: ${browser.errors.join('; ')}`);
    await browser.close();
  }
  if (station) await station.stop();
});

test('a realistic-mode shot shows the tool as dark metal along its shaft', async () => {
  assert.ok(views.length, 'GET /api/views has no views (no CT loaded)');
  // The lateral view: the probe's shaft (tilted up, towards anterior) lies
  // across the image there.
  const index = views.findIndex((v) => Math.abs(v.angles.orbital) === 90 && v.angles.angular === 0);
  assert.ok(index >= 0 && index < 9, `no lateral view among ${views.map((v) => v.id).join(', ')}`);
  const view = views[index];
  await page.goto(`${station.base}/?mode=realistic`);
  await page.waitForSelector('body[data-ready="true"][data-mode="realistic"]');
  await page.keyboard.press(String(index + 1));
  await page.waitForSelector(`canvas#fluoro[data-view="${view.id}"]`);
  await page.waitForSelector('body[data-tool-visible="true"]');
  await page.click('#shot-button');
  await page.waitForSelector('canvas#fluoro[data-shot="1"]', { timeout: 20000 });
  await screenshot(page, 'shot-lateral');

  // In the page: the shot (the canvas' image) against the view's plain
  // image, sampled along the held tool's shaft as the view's P projects it.
  const result = await page.evaluate(async (id) => {
    const { toolInWorld, project } = await import('/js/geometry.js');
    const { fluoro, state } = window.station;
    const load = (src) => new Promise((resolve, reject) => {
      const img = new Image();
      img.onload = () => resolve(img);
      img.onerror = () => reject(new Error(`cannot load ${src}`));
      img.src = src;
    });
    const pixels = (img) => {
      const c = document.createElement('canvas');
      c.width = img.naturalWidth; c.height = img.naturalHeight;
      const g = c.getContext('2d');
      g.drawImage(img, 0, 0);
      return { w: c.width, h: c.height, d: g.getImageData(0, 0, c.width, c.height).data };
    };
    const shot = pixels(fluoro.image);
    const plain = pixels(await load(`/api/views/${encodeURIComponent(id)}/image.jpg`));
    const at = (im, u, v) => im.d[4 * (Math.round(v) * im.w + Math.round(u))];
    const tool = toolInWorld(state.heldPoses[0]);
    if (!tool || !tool.end) return { error: `no held tool with a shaft: ${JSON.stringify(state.heldPoses)}` };
    const P = fluoro.view.P;
    const inField = (p) => p && Math.hypot(p[0] - shot.w / 2, p[1] - shot.h / 2) < 0.45 * shot.w;
    let along = 0, dark = 0;
    const misses = [];
    const shaftPx = [];
    for (let f = 0.05; f <= 0.95; f += 0.05) {
      const p = project(P, tool.tip.map((x, i) => x + f * (tool.end[i] - x)));
      if (!inField(p)) continue;
      shaftPx.push(p);
      along += 1;
      // Metal: much darker than the same pixel without the tool, or black
      // where that pixel was dark already (bone).
      const s = at(shot, p[0], p[1]), b = at(plain, p[0], p[1]);
      if (s + 50 < b || s < 25) dark += 1;
      else misses.push({ p, shot: s, plain: b });
    }
    // Away from the shaft (over 25 px from every sample) the images agree.
    let far = 0, same = 0;
    for (let v = 8; v < shot.h - 8; v += 16) {
      for (let u = 8; u < shot.w - 8; u += 16) {
        if (shaftPx.some((p) => Math.hypot(p[0] - u, p[1] - v) < 25)) continue;
        far += 1;
        if (Math.abs(at(shot, u, v) - at(plain, u, v)) <= 10) same += 1;
      }
    }
    return { along, dark, misses, far, same, size: [shot.w, shot.h], plainSize: [plain.w, plain.h] };
  }, view.id);
  assert.ok(!result.error, result.error);
  assert.deepEqual(result.size, result.plainSize);
  assert.ok(result.along >= 8, `only ${result.along} shaft samples in the field: ${JSON.stringify(result)}`);
  assert.equal(result.dark, result.along, `shaft samples dark in the shot: ${JSON.stringify(result)}`);
  assert.ok(result.same >= 0.98 * result.far, `away from the tool the shot differs: ${JSON.stringify(result)}`);
  // The shaft overlay is not drawn over a shot (the metal is in the image); the tip mark is.
  assert.ok(await page.getAttribute('#fluoro', 'data-tip-px'));
});
