// The soak test behind scripts/soak: station-server for MINUTES with four
// scripted camera agents at 120 Hz (the demo rig's two cameras and two more
// turned 20 degrees about the workspace centre), 50 /ws/live clients and a
// recording session. Samples the server's RSS every 5 s and checks, after a
// warm-up: RSS growth <= 5 %, no pose lost for any live client (each sees
// every pose of the check window, and the server drops none), no error in
// the server's log. Prints its figures; exits 1 when a check fails.
//
// Usage: node --experimental-websocket tests/soak/soak.mjs [MINUTES]
// (STATION_BINARY_DIR: the folder of station-server, as for the e2e tests).
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { Worker } from 'node:worker_threads';

import { Station, artifactsDir, sleep, AGENT_TOKEN } from '../e2e/harness.mjs';
import { startScriptedAgents, workspaceCentre } from '../e2e/scripted-agent.mjs';

const minutes = Number(process.argv[2] || 10);
const kAgentsFps = 120;
const kLiveClients = 50;
const kMaxRssGrowth = 0.05;
const totalMs = minutes * 60000;
const warmupMs = Math.min(120000, Math.max(30000, totalMs / 5));

const matMul = (A, B) => A.map((row) => B[0].map((_, j) => row.reduce((s, v, k) => s + v * B[k][j], 0)));
const matVec = (A, v) => A.map((row) => row.reduce((s, x, k) => s + x * v[k], 0));
const transpose = (A) => A[0].map((_, j) => A.map((row) => row[j]));

// A camera turned by `deg` about the vertical (world z) axis through `c`:
// x_cam = R (Q^T (x - c) + c) + t, so R' = R Q^T and t' = t + R (c - Q^T c).
function turned(cam, deg, c, name) {
  const a = (deg * Math.PI) / 180;
  const Qt = transpose([[Math.cos(a), -Math.sin(a), 0], [Math.sin(a), Math.cos(a), 0], [0, 0, 1]]);
  const shift = matVec(cam.R, c.map((v, i) => v - matVec(Qt, c)[i]));
  return { ...cam, name, R: matMul(cam.R, Qt), t: cam.t.map((v, i) => v + shift[i]) };
}

function fourCameraCalibration(dir) {
  const demo = JSON.parse(fs.readFileSync(new URL('../../data/demo/calibration.json', import.meta.url), 'utf8'));
  const c = workspaceCentre(demo.cameras);
  const extra = demo.cameras.map((cam, i) => turned(cam, i === 0 ? -20 : 20, c, `${cam.name}2`));
  const file = path.join(dir, 'calibration-4cam.json');
  fs.writeFileSync(file, JSON.stringify({ ...demo, cameras: [...demo.cameras, ...extra] }, null, 1));
  return file;
}

// The live clients run in worker threads (live_clients.mjs); `ask` sends one
// a request and resolves with its answer.
function startLiveClients(port, count, workers = 2) {
  const pool = Array.from({ length: workers }, (_, i) =>
    new Worker(new URL('./live_clients.mjs', import.meta.url), { workerData: { port, count: Math.floor(count / workers) + (i < count % workers ? 1 : 0) } }));
  const ask = (w, type, extra = {}) => new Promise((resolve) => {
    w.once('message', resolve);
    w.postMessage({ type, ...extra });
  });
  return {
    setWindow: (window) => pool.forEach((w) => w.postMessage({ type: 'window', window })),
    progress: async () => (await ask(pool[0], 'progress')).total,
    report: async () => (await Promise.all(pool.map((w) => ask(w, 'report')))).flatMap((r) => r.clients),
    stop: () => Promise.all(pool.map((w) => w.terminate())),
  };
}

function rssKb(pid) {
  const m = /VmRSS:\s+(\d+) kB/.exec(fs.readFileSync(`/proc/${pid}/status`, 'utf8'));
  return m ? Number(m[1]) : NaN;
}

async function metric(base, name) {
  const text = await (await fetch(`${base}/metrics`)).text();
  const m = new RegExp(`^${name} (\\S+)$`, 'm').exec(text);
  return m ? Number(m[1]) : NaN;
}

async function api(station, token, method, pathname, body) {
  const r = await station.json(pathname, { method, headers: { Authorization: `Bearer ${token}`, 'Content-Type': 'application/json' },
    ...(body ? { body: JSON.stringify(body) } : {}) });
  if (r.status >= 300) throw new Error(`${method} ${pathname}: ${r.status} ${JSON.stringify(r.body)}`);
  return r.body;
}

async function main() {
  fs.mkdirSync(artifactsDir, { recursive: true });
  const tmp = fs.mkdtempSync(path.join(os.tmpdir(), 'station-soak-'));
  const calibration = fourCameraCalibration(tmp);
  const station = await new Station('soak').start({ agents: false, calibration });
  const agents = startScriptedAgents({ port: station.port, token: AGENT_TOKEN, calibrationPath: calibration, fps: kAgentsFps });
  const live = startLiveClients(station.port, kLiveClients);
  const token = await station.instructorToken();
  if (!token) throw new Error('instructor login failed (see tests/e2e/artifacts/soak-user-add.log)');
  const session = await api(station, token, 'POST', '/api/sessions', { trainee: 'soak trainee', task: 'soak' });
  await api(station, token, 'POST', `/api/sessions/${session.id}/start`);

  const pid = station.server.pid;
  const rss = [];
  const t0 = Date.now();
  let dropped0 = NaN, poses0 = NaN, metricsT0 = 0, windowSet = false;
  console.log(`soak: ${minutes} min, 4 agents x ${kAgentsFps} Hz, ${kLiveClients} live clients, warm-up ${warmupMs / 1000} s`);
  while (Date.now() - t0 < totalMs) {
    await sleep(5000);
    const elapsed = Date.now() - t0;
    rss.push({ t: elapsed, kb: rssKb(pid) });
    if (!windowSet && elapsed >= warmupMs) {
      // The check window starts now on the server's clock (the agents send server time).
      windowSet = true;
      live.setWindow({ from: Date.now() * 1000, to: (t0 + totalMs - 3000) * 1000 });
      dropped0 = await metric(station.base, 'station_live_dropped_total');
      poses0 = await metric(station.base, 'station_poses_out_total');
      metricsT0 = Date.now();
    }
    if (elapsed % 60000 < 5000) console.log(`  ${Math.round(elapsed / 1000)} s: RSS ${(rss.at(-1).kb / 1024).toFixed(1)} MiB, poses per client ${await live.progress()}`);
  }
  await sleep(1500);  // the last window poses in flight
  const dropped = (await metric(station.base, 'station_live_dropped_total')) - dropped0;
  const posesOut = (await metric(station.base, 'station_poses_out_total')) - poses0;
  const metricsS = (Date.now() - metricsT0) / 1000;
  const stopped = await api(station, token, 'POST', `/api/sessions/${session.id}/stop`);
  const recorded = await api(station, token, 'GET', `/api/sessions/${session.id}`);
  const clients = await live.report();
  agents.stop();
  await live.stop();
  await station.stop();
  return report({ station, rss, clients, dropped, posesOut, metricsS, stopped, recorded });
}

function report({ station, rss, clients, dropped, posesOut, metricsS, stopped, recorded }) {
  const after = rss.filter((s) => s.t >= warmupMs);
  const base = after[0].kb, peak = Math.max(...after.map((s) => s.kb)), last = after.at(-1).kb;
  const growth = (peak - base) / base;
  const counts = clients.map((c) => c.inWindow);
  const most = Math.max(...counts), least = Math.min(...counts);
  const log = fs.readFileSync(station.server.logPath, 'utf8');
  const errors = log.split('\n').filter((l) => /\[(error|critical)\]/.test(l));
  const warnings = log.split('\n').filter((l) => /\[warning\]/.test(l)).length;
  const windowS = (Number(counts.length && (rss.at(-1).t - warmupMs)) / 1000).toFixed(0);
  const samples = recorded.sample_count ?? recorded.samples ?? '?';
  const checks = [
    [`RSS growth after warm-up ${(growth * 100).toFixed(2)} % <= ${kMaxRssGrowth * 100} % (${(base / 1024).toFixed(1)} -> peak ${(peak / 1024).toFixed(1)}, last ${(last / 1024).toFixed(1)} MiB)`, growth <= kMaxRssGrowth],
    [`every live client got every pose of the ~${windowS} s window: min ${least} = max ${most} per client; server dropped ${dropped} for slow clients`, least === most && most > 0 && dropped === 0],
    [`no client closed, none saw a pose out of order (${clients.filter((c) => c.closed).length} closed, ${clients.reduce((s, c) => s + c.outOfOrder, 0)} out of order)`, clients.every((c) => !c.closed && c.outOfOrder === 0)],
    [`no error in the server log (${errors.length} errors, ${warnings} warnings)`, errors.length === 0],
    [`the session recorded samples (${samples})`, Number(samples) > 0],
  ];
  const visible = clients[0].visible / Math.max(1, clients[0].total);
  console.log(`\nsoak figures: ${minutes} min; poses out after warm-up ${posesOut} (${(posesOut / metricsS).toFixed(1)} /s), visible ${(visible * 100).toFixed(1)} % (client 0); session ${stopped.id} samples ${samples}`);
  console.log(`RSS MiB every 5 s: ${rss.map((s) => (s.kb / 1024).toFixed(1)).join(' ')}`);
  for (const [what, ok] of checks) console.log(`${ok ? 'ok  ' : 'FAIL'} ${what}`);
  if (errors.length) console.log(errors.slice(0, 5).join('\n'));
  console.log(`server log: ${station.server.logPath}`);
  return checks.every(([, ok]) => ok) ? 0 : 1;
}

main().then((code) => process.exit(code), (err) => { console.error(`soak: ${err.stack || err}`); process.exit(1); });
