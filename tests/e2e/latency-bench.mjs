// Live pose latency and visibility with pi-agent sim cameras (not a test:
// a measurement; run by hand). Starts station-server on a rig's true
// calibration, one sim agent per camera rendering the probe, and reads
// /ws/live for a while: for each pose, capture -> pose made on the server
// (the verification's figure), its server part (the set's last frame read
// -> pose, `latency_us`), and capture -> pose received here; the share of
// poses not visible with their reasons, and the synchroniser's counters.
//
//   cd tests/e2e && STATION_BINARY_DIR=$PWD/../../build/release/bin \
//     node --experimental-websocket latency-bench.mjs [--rig 2|4] [--seconds S] [--fps F] [--path random|static|figure8]

import path from 'node:path';
import { parseArgs } from 'node:util';
import { Station, repoRoot, sleep } from './harness.mjs';

const { values: opt } = parseArgs({
  options: {
    rig: { type: 'string', default: '2' },
    seconds: { type: 'string', default: '20' },
    fps: { type: 'string', default: '15' },
    path: { type: 'string', default: 'random' },
    noise: { type: 'string', default: '0.5' },
  },
});
const rigs = { 2: 'calibration.json', 4: 'calibration-4cam.json' };
const calibration = path.join(repoRoot, 'data', 'demo', rigs[opt.rig]);
const cameras = opt.rig === '4' ? ['left', 'right', 'back_left', 'back_right'] : ['left', 'right'];

const quantile = (xs, q) => {
  if (!xs.length) return NaN;
  const s = [...xs].sort((a, b) => a - b);
  return s[Math.min(s.length - 1, Math.floor(q * (s.length - 1)))];
};
const line = (name, us) => `${name.padEnd(34)} mean ${(us.reduce((a, b) => a + b, 0) / us.length / 1000).toFixed(1).padStart(6)} ms` +
  `  p50 ${(quantile(us, 0.5) / 1000).toFixed(1).padStart(6)}  p95 ${(quantile(us, 0.95) / 1000).toFixed(1).padStart(6)}  max ${(Math.max(...us) / 1000).toFixed(1).padStart(6)}`;

async function metric(station, name) {
  const r = await fetch(`${station.base}/metrics`);
  const m = (await r.text()).match(new RegExp(`^${name} (\\d+)`, 'm'));
  return m ? Number(m[1]) : NaN;
}

const station = await new Station('latency-bench').start({ agents: false, calibration });
try {
  station.startSimAgents(`scene=probe,path=${opt.path},fps=${opt.fps},clutter=0,decoys=0,noise=2,centroid_noise=${opt.noise}`, { cameras });
  await station.waitForVisiblePoses(60000);
  await sleep(2000);  // past the agents' start
  const counters = async () => ({ late: await metric(station, 'station_late_frames_total'),
    incomplete: await metric(station, 'station_incomplete_sets_total'), timedOut: await metric(station, 'station_timed_out_sets_total'),
    out: await metric(station, 'station_poses_out_total') });
  const before = await counters();
  const received = [];
  const ws = new WebSocket(`ws://127.0.0.1:${station.port}/ws/live`);
  ws.onmessage = (e) => {
    const now_us = Date.now() * 1000;
    const m = JSON.parse(e.data);
    if (m.type === 'pose') received.push({ ...m, received_us: now_us });
  };
  await sleep(Number(opt.seconds) * 1000);
  ws.close();
  const after = await counters();
  const visible = received.filter((p) => p.visible);
  const reasons = {};
  for (const p of received.filter((q) => !q.visible)) {
    const k = `${p.reason} [${Object.entries(p.markers_seen || {}).map(([c, n]) => `${c}:${n}`).join(' ')}]`;
    reasons[k] = (reasons[k] || 0) + 1;
  }
  const camerasUsed = {};
  for (const p of visible) camerasUsed[p.cameras.length] = (camerasUsed[p.cameras.length] || 0) + 1;
  console.log(`${cameras.length} sim cameras at ${opt.fps} fps, path ${opt.path}, ${opt.seconds} s: ${received.length} poses, ` +
    `${visible.length} visible (${(100 * visible.length / received.length).toFixed(1)}%)`);
  console.log(`visible poses by cameras used: ${JSON.stringify(camerasUsed)}`);
  console.log(`sync: ${after.out - before.out} poses out, ${after.incomplete - before.incomplete} incomplete sets ` +
    `(${after.timedOut - before.timedOut} after waiting for a camera in vain), ${after.late - before.late} late frames`);
  for (const [k, n] of Object.entries(reasons).sort((a, b) => b[1] - a[1]).slice(0, 12)) console.log(`  not visible x${n}: ${k}`);
  if (visible.length) {
    console.log(line('capture -> pose received here', visible.map((p) => p.received_us - p.t_us)));
    console.log(line('last frame read -> pose (server)', visible.map((p) => p.latency_us)));
  }
} finally {
  await station.stop();
}
