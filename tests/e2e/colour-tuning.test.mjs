// Colour tuning from the dashboard (issue 14) against the real station-server
// (--setup) and a pi-agent on a still sim: scene, started with a config whose red
// range (H 140-150) matches nothing, so marker 4 is not found. The
// instructor opens the camera card's tuner, learns red by clicking the red
// marker in the preview (its position from the scene's ground truth), and
// applies it: the agent then reports all four markers, its config file holds
// the new range (the old one kept as .last-good), an invalid range is
// refused naming the field, and a restarted agent keeps the learnt colours.

import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { spawnSync } from 'node:child_process';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { Station, AGENT_TOKEN, binary, launchBrowser, screenshot, sleep, startProcess, stopProcess, waitFor } from './harness.mjs';

const WRONG = { markers: [{ id: 4, name: 'red', h: [140, 150] }] };
let station, browser, page, agent, dir, configPath, scene, truth, token;
let learnt = null;

const agentArgs = () => ['--server', `ws://127.0.0.1:${station.port}`, '--camera', 'left', '--source', scene,
  '--preview-every', '5', '--config', configPath, '--token', AGENT_TOKEN];

const leftStatus = async () => {
  const r = await station.json('/api/cameras');
  return (r.body || []).find((c) => c.name === 'left');
};

before(async () => {
  dir = fs.mkdtempSync(path.join(os.tmpdir(), 'station-colour-'));
  configPath = path.join(dir, 'markers.json');
  fs.writeFileSync(configPath, JSON.stringify(WRONG));
  // --setup (no calibration): the agent's own 640x480 camera is admitted.
  station = await new Station('colour').start({ agents: false, setup: true });
  // A still probe near the camera (spheres ~16 px across, 12 in the 480 px
  // preview), no clutter or light change: the markers stay where the ground
  // truth says. noise=1, not 0: noise-free spheres get no quality score.
  scene = 'sim:camera=left,width=640,height=480,distance=400,path=static,fps=15,clutter=0,decoys=0,noise=1,light=0,seed=1';
  const gt = path.join(dir, 'gt.jsonl');
  const once = spawnSync(binary('pi-agent'), ['--source', `${scene},frames=1,gt=${gt}`, '--camera', 'left', '--config', configPath],
    { encoding: 'utf8', timeout: 30000 });
  assert.equal(once.status, 0, `pi-agent ground-truth run failed: ${once.stderr}`);
  truth = JSON.parse(fs.readFileSync(gt, 'utf8').split('\n')[0]).markers.find((m) => m.id === 4);
  assert.ok(truth?.in_image, 'the red marker is not in the image of the still scene');
  agent = startProcess('colour-agent-left', binary('pi-agent'), agentArgs());
  await waitFor(async () => (await leftStatus())?.connected, { timeoutMs: 20000, what: 'the left agent connected' });
  browser = await launchBrowser({ width: 1600, height: 1300 });
  page = browser.page;
  token = await station.instructorToken();
});

after(async () => {
  if (browser) {
    assert.deepEqual(browser.errors, [], `page errors: ${browser.errors.join('; ')}`);
    await browser.close();
  }
  await stopProcess(agent);
  if (station) await station.stop();
  if (dir) fs.rmSync(dir, { recursive: true, force: true });
});

test('with the wrong red range the agent misses marker 4', async () => {
  await sleep(1500);
  const c = await waitFor(async () => { const s = await leftStatus(); return s?.last_frame_age_ms >= 0 && s; }, { what: 'frames from left' });
  assert.equal(c.markers_seen, 3, `markers seen with the wrong red range: ${c.markers_seen}`);
});

test('the dashboard learns red from the preview, applies it, and the agent finds marker 4', async () => {
  await station.loginDashboard(page);
  const card = '.camera-card[data-camera="left"]';
  await page.waitForSelector(`${card}[data-state="ok"]`, { timeout: 15000 });
  await page.click(`${card} .tune-toggle`);
  await page.waitForSelector(`${card} .colour-tuner[data-ready="true"] .tune-canvas[data-loaded]`, { timeout: 15000 });
  const field = (id, f) => `${card} input[data-id="${id}"][data-field="${f}"]`;
  assert.equal(await page.inputValue(field(4, 'h_min')), '140', 'the tuner does not show the range in force');
  const masks = async () => JSON.parse(await page.getAttribute(`${card} .tune-canvas`, 'data-masks'));
  assert.ok((await masks())['4'] < 10, `red mask with the wrong range: ${(await masks())['4']} px`);
  assert.ok((await masks())['1'] > 10, 'no green mask over the green marker');

  // Learn: arm it for #4, click the red marker where the ground truth puts it.
  await page.click(`${card} .tune-learn[data-id="4"]`);
  const { width, height } = await leftStatus();
  const box = await page.$eval(`${card} .tune-canvas`, (c) => { const r = c.getBoundingClientRect(); return { x: r.x, y: r.y, w: r.width, h: r.height }; });
  await page.mouse.click(box.x + ((truth.u + 0.5) / width) * box.w, box.y + ((truth.v + 0.5) / height) * box.h);
  await page.waitForSelector(`${card} .colour-tuner[data-learnt="4"]`, { timeout: 5000 });
  learnt = {};
  for (const f of ['h_min', 'h_max', 's_min', 's_max', 'v_min', 'v_max']) learnt[f] = Number(await page.inputValue(field(4, f)));
  // Red straddles H 0: the learnt range wraps (or starts at 0) and leaves green, yellow, blue out.
  const inRange = (h) => (learnt.h_min <= learnt.h_max ? h >= learnt.h_min && h <= learnt.h_max : h >= learnt.h_min || h <= learnt.h_max);
  assert.ok(inRange(0) || inRange(179), `learnt red hue range ${learnt.h_min}-${learnt.h_max} does not hold red`);
  for (const h of [30, 60, 120]) assert.ok(!inRange(h), `learnt red hue range ${learnt.h_min}-${learnt.h_max} holds H ${h}`);
  assert.ok((await masks())['4'] > 10, 'the learnt range masks nothing in the preview');
  await screenshot(page, 'colour-tuning-learnt');

  await page.click(`${card} .tune-apply`);
  await page.waitForSelector(`${card} .colour-tuner[data-applied="accepted"]`, { timeout: 10000 });
  assert.match(await page.textContent(`${card} .tune-result`), /Applied: left uses it now and saved it/);
  await waitFor(async () => (await leftStatus())?.markers_seen === 4, { timeoutMs: 10000, what: 'the agent reporting marker 4 after Apply' });
  await screenshot(page, 'colour-tuning-applied');

  // Saved on the agent: the file holds the new range, the old one is kept.
  const saved = JSON.parse(fs.readFileSync(configPath, 'utf8')).markers.find((m) => m.id === 4);
  assert.deepEqual(saved.h, [learnt.h_min, learnt.h_max]);
  assert.deepEqual(JSON.parse(fs.readFileSync(`${configPath}.last-good`, 'utf8')), WRONG);
});

test('an invalid range is refused with the field named, and nothing changes', async () => {
  assert.ok(learnt, 'needs the learnt range of the previous test');
  const card = '.camera-card[data-camera="left"]';
  const field = `${card} input[data-id="4"][data-field="s_min"]`;
  await page.fill(field, '300');
  await page.click(`${card} .tune-apply`);
  await page.waitForSelector(`${card} .colour-tuner[data-applied="refused"]`, { timeout: 10000 });
  const text = await page.textContent(`${card} .tune-result`);
  assert.match(text, /Not applied: .*markers\[\d\]\.s \(#4 red\): values must be 0\.\.255/, text);
  await screenshot(page, 'colour-tuning-refused');
  await page.fill(field, String(learnt.s_min));
  const r = await station.json('/api/cameras/left/config', { headers: { Authorization: `Bearer ${token}` } });
  assert.equal(r.status, 200, JSON.stringify(r.body));
  assert.deepEqual(r.body.config.markers.find((m) => m.id === 4).s, [learnt.s_min, learnt.s_max]);
  assert.equal((await leftStatus()).markers_seen, 4);
});

test('a restarted agent keeps the learnt colours', async () => {
  assert.ok(learnt, 'needs the learnt range of the previous test');
  await stopProcess(agent);
  await waitFor(async () => !(await leftStatus())?.connected, { what: 'the left agent gone' });
  agent = startProcess('colour-agent-left-restarted', binary('pi-agent'), agentArgs());
  const auth = { headers: { Authorization: `Bearer ${token}` } };
  const r = await waitFor(async () => { const x = await station.json('/api/cameras/left/config', auth); return x.status === 200 && x; },
    { timeoutMs: 20000, what: 'the restarted agent reporting its config' });
  assert.deepEqual(r.body.config.markers.find((m) => m.id === 4).h, [learnt.h_min, learnt.h_max]);
  assert.equal(r.body.persisted, true);
  await waitFor(async () => (await leftStatus())?.markers_seen === 4, { timeoutMs: 15000, what: 'marker 4 found after the restart' });
});
