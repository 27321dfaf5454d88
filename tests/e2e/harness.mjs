// Test harness for the browser tests: starts the real station-server on a
// free port with a temporary --data folder and a test instructor, two
// simulated pi-agents (sim: sources) feeding it, and headless Debian
// Chromium driven by playwright-core. Logs and screenshots go to artifacts/.

import { spawn, spawnSync } from 'node:child_process';
import fs from 'node:fs';
import net from 'node:net';
import os from 'node:os';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { chromium } from 'playwright-core';
import { startScriptedAgents } from './scripted-agent.mjs';

const here = path.dirname(fileURLToPath(import.meta.url));
export const repoRoot = path.resolve(here, '..', '..');
export const artifactsDir = path.join(here, 'artifacts');
fs.mkdirSync(artifactsDir, { recursive: true });

export const INSTRUCTOR = { user: 'e2e-instructor', password: 'correct horse battery staple' };
export const AGENT_TOKEN = 'e2e-agent-token-0123456789abcdef';

export const CHROMIUM = process.env.CHROMIUM || '/usr/bin/chromium';
const CHROMIUM_ARGS = ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
  '--disable-background-networking', '--disable-component-update', '--disable-sync'];

/** Folder of station-server and pi-agent: env STATION_BINARY_DIR (ctest sets it), else build/release/bin. */
export function binaryDir() {
  return process.env.STATION_BINARY_DIR || path.join(repoRoot, 'build', 'release', 'bin');
}

export function binary(name) {
  // Accept the build folder itself as well as its bin/ (build/release or build/release/bin).
  const dir = binaryDir();
  const p = [path.join(dir, name), path.join(dir, 'bin', name)].find((f) => fs.existsSync(f)) || path.join(dir, name);
  if (!fs.existsSync(p)) {
    throw new Error(`${name} not found in ${binaryDir()}: build it first (cmake --build --preset release) or set STATION_BINARY_DIR`);
  }
  return p;
}

export function freePort() {
  return new Promise((resolve, reject) => {
    const s = net.createServer();
    s.unref();
    s.on('error', reject);
    s.listen(0, '127.0.0.1', () => {
      const { port } = s.address();
      s.close(() => resolve(port));
    });
  });
}

export const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

async function waitFor(fn, { timeoutMs = 20000, intervalMs = 100, what = 'condition' } = {}) {
  const end = Date.now() + timeoutMs;
  let lastErr;
  while (Date.now() < end) {
    try {
      const v = await fn();
      if (v) return v;
    } catch (e) {
      lastErr = e;
    }
    await sleep(intervalMs);
  }
  throw new Error(`timed out after ${timeoutMs} ms waiting for ${what}${lastErr ? `: ${lastErr.message}` : ''}`);
}

function logStream(name) {
  return fs.createWriteStream(path.join(artifactsDir, `${name}.log`), { flags: 'w' });
}

export function startProcess(name, cmd, args, env = {}) {
  const log = logStream(name);
  log.write(`$ ${cmd} ${args.join(' ')}\n`);
  const child = spawn(cmd, args, { env: { ...process.env, ...env }, stdio: ['ignore', 'pipe', 'pipe'] });
  child.stdout.pipe(log, { end: false });
  child.stderr.pipe(log, { end: false });
  child.exited = new Promise((resolve) => child.on('exit', (code, signal) => { log.write(`\n[exit ${code ?? signal}]\n`); resolve(code ?? signal); }));
  child.logPath = log.path;
  return child;
}

export async function stopProcess(child, timeoutMs = 5000) {
  if (!child || child.exitCode !== null || child.signalCode !== null) return;
  child.kill('SIGTERM');
  const done = await Promise.race([child.exited.then(() => true), sleep(timeoutMs).then(() => false)]);
  if (!done) {
    child.kill('SIGKILL');
    await child.exited;
  }
}

function tail(file, n = 30) {
  try {
    return fs.readFileSync(file, 'utf8').split('\n').slice(-n).join('\n');
  } catch {
    return '';
  }
}

/**
 * A running station: server + agents. `name` prefixes the log files.
 * Options: agents (default true).
 */
export class Station {
  constructor(name) {
    this.name = name;
    this.agents = [];
  }

  /**
   * Options: agents (true: two pi-agent sim processes; 'scripted': scripted
   * agents driven by `poseAt`, see scripted-agent.mjs; false: none), ct (a CT
   * for --ct instead of the bundled pelvis), poseAt, scene (scripted agents:
   * world markers per instant instead of the probe; `station.scripted.setScene`
   * changes it while running), noisePx (scripted: centroid noise SD), setup
   * (start with --setup: no calibration), raw (--raw: poses without the
   * jitter filter, whose lag on a moving tool is not calibration error),
   * calibration (a calibration.json for the server and the scripted agents
   * instead of the bundled demo rig), tool (a tool file for --tool).
   */
  async start({ agents = true, ct = null, poseAt = undefined, scene = null, noisePx = 0, setup = false, raw = false, calibration = null, tool = null, args = [] } = {}) {
    this.poseAt = poseAt;
    this.scene = scene;
    this.noisePx = noisePx;
    this.port = await freePort();
    this.base = `http://127.0.0.1:${this.port}`;
    this.dataDir = fs.mkdtempSync(path.join(os.tmpdir(), 'station-e2e-'));
    // The bundled demo rig, as scripts/run-station uses it: server and agents share it.
    this.calibration = calibration || path.join(repoRoot, 'data', 'demo', 'calibration.json');
    const server = binary('station-server');

    // A test instructor: `station-server user add NAME --data DIR`, password on stdin.
    const add = spawnSync(server, ['user', 'add', INSTRUCTOR.user, '--data', this.dataDir], { input: `${INSTRUCTOR.password}\n`, encoding: 'utf8', timeout: 15000, killSignal: 'SIGKILL' });
    fs.writeFileSync(path.join(artifactsDir, `${this.name}-user-add.log`), `${add.stdout}\n${add.stderr}\n[exit ${add.status}]\n`);
    this.userAdded = add.status === 0;

    this.server = startProcess(`${this.name}-server`, server, [
      '--port', String(this.port), '--bind', '127.0.0.1', '--data', this.dataDir,
      ...(setup ? ['--setup'] : ['--calibration', this.calibration]),
      '--web', path.join(repoRoot, 'web'), '--agent-token', AGENT_TOKEN,
      ...(ct ? ['--ct', ct] : []),
      ...(raw ? ['--raw'] : []),
      ...(tool ? ['--tool', tool] : []),
      ...args,  // further flags of a test's own
    ], { STATION_SOURCE_DIR: repoRoot });
    await waitFor(async () => {
      if (this.server.exitCode !== null) throw new Error(`station-server exited:\n${tail(this.server.logPath)}`);
      const r = await fetch(`${this.base}/api/health`);
      return r.ok;
    }, { timeoutMs: 60000, what: `station-server on port ${this.port} (log ${this.server.logPath})` });
    if (agents === 'scripted') this.startScripted();
    else if (agents) await this.startAgents();
    return this;
  }

  startScripted() {
    this.scripted = startScriptedAgents({ port: this.port, token: AGENT_TOKEN, calibrationPath: this.calibration, poseAt: this.poseAt,
      scene: this.scene, noisePx: this.noisePx });
  }

  async startAgents() {
    if (process.env.STATION_E2E_AGENT === 'scripted') {
      this.startScripted();
      return;
    }
    const agent = binary('pi-agent');
    const help = spawnSync(agent, ['--help'], { encoding: 'utf8' });
    const helpText = `${help.stdout}${help.stderr}`;
    const tokenFlag = ['--agent-token', '--token'].find((f) => helpText.includes(f));
    for (const camera of ['left', 'right']) {
      // An uncluttered, noise-free scene: rendering stays well above 30 fps on
      // a busy CI machine (the tracking itself is tested elsewhere).
      const args = ['--server', `ws://127.0.0.1:${this.port}`, '--camera', camera,
        '--source', `sim:calibration=${this.calibration},camera=${camera},path=figure8,fps=30,clutter=0,decoys=0,noise=0`,
        '--preview-every', '15'];
      if (tokenFlag) args.push(tokenFlag, AGENT_TOKEN);
      this.agents.push(startProcess(`${this.name}-agent-${camera}`, agent, args, { STATION_AGENT_TOKEN: AGENT_TOKEN }));
    }
  }

  /**
   * Two pi-agent sim processes rendering the rig's cameras with `sim` (extra
   * sim: keys, e.g. 'scene=wand,path=random'); `gt` maps a camera to a
   * ground-truth JSONL path; `cameras` which of the rig's cameras run.
   */
  startSimAgents(sim, { gt = {}, config = null, cameras = ['left', 'right'] } = {}) {
    const agent = binary('pi-agent');
    for (const camera of cameras) {
      const source = `sim:calibration=${this.calibration},camera=${camera},seed=1,${sim}${gt[camera] ? `,gt=${gt[camera]}` : ''}`;
      const args = ['--server', `ws://127.0.0.1:${this.port}`, '--camera', camera, '--source', source, '--token', AGENT_TOKEN,
        ...(config ? ['--config', config] : [])];
      this.agents.push(startProcess(`${this.name}-agent-${camera}-${this.agents.length}`, agent, args));
    }
  }

  async stopAgents() {
    this.scripted?.stop();
    this.scripted = null;
    await Promise.all(this.agents.map((a) => stopProcess(a)));
    this.agents = [];
  }

  /** Resolves once /ws/live carries visible poses. */
  async waitForVisiblePoses(timeoutMs = 45000) {
    const client = this.liveClient();
    try {
      await waitFor(() => client.poses.some((p) => p.visible), {
        timeoutMs,
        what: `visible poses on /ws/live (${client.poses.length} poses seen, none visible; agent logs: ${this.agents.map((a) => a.logPath).join(', ') || 'scripted agents'}). ` +
          'If the sim agents run but the tool is never visible, their probes do not agree in the world frame; STATION_E2E_AGENT=scripted uses a world-frame probe instead (docs/web.md)',
      });
    } finally {
      client.close();
    }
  }

  async stop() {
    await this.stopAgents();
    await stopProcess(this.server);
    // STATION_E2E_KEEP_DATA=1 keeps --data (captures, calibrations) for a look afterwards.
    if (process.env.STATION_E2E_KEEP_DATA) console.log(`kept the server's data in ${this.dataDir}`);
    else fs.rmSync(this.dataDir, { recursive: true, force: true });
  }

  /** GET /api/views, waiting while the server still renders them (5xx); [] when it has none (404). */
  async views(timeoutMs = 60000) {
    const end = Date.now() + timeoutMs;
    for (;;) {
      const r = await this.json('/api/views');
      if (r.status === 200) return Array.isArray(r.body) ? r.body : r.body?.views || [];
      if (r.status === 404 || Date.now() > end) return [];
      await sleep(500);
    }
  }

  async json(pathname, options = {}) {
    const r = await fetch(`${this.base}${pathname}`, options);
    const text = await r.text();
    let body = null;
    try { body = text ? JSON.parse(text) : null; } catch { body = text; }
    return { status: r.status, body, headers: r.headers };
  }

  /** Logs the test instructor in over REST; resolves to the bearer token (null when the server refuses). */
  async instructorToken() {
    const r = await this.json('/api/login', { method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(INSTRUCTOR) });
    return r.status === 200 ? r.body?.token || null : null;
  }

  /** Opens the dashboard (at `route`) in `page` and logs the test instructor in through its form. */
  async loginDashboard(page, route = '/dashboard') {
    await page.goto(`${this.base}${route}`);
    await page.waitForSelector('#login-form');
    await page.fill('#login-user', INSTRUCTOR.user);
    await page.fill('#login-password', INSTRUCTOR.password);
    await page.click('#login-submit');
  }

  /** Our own /ws/live client (independent of the page's): keeps every pose by t_us. */
  liveClient() {
    const ws = new WebSocket(`ws://127.0.0.1:${this.port}/ws/live`);
    const client = { poses: [], byTime: new Map(), cameras: null, others: [], ws, close: () => ws.close() };
    ws.onmessage = (e) => {
      const m = JSON.parse(e.data);
      if (m.type === 'pose') {
        client.poses.push(m);
        client.byTime.set(String(m.t_us), m);
        if (client.poses.length > 5000) client.byTime.delete(String(client.poses.shift().t_us));
      } else if (m.type === 'cameras') client.cameras = m;
      else client.others?.push(m);
    };
    return client;
  }
}

/** Headless Chromium with a fresh profile; returns {browser (context), page, close}. */
export async function launchBrowser({ width = 1920, height = 1080 } = {}) {
  const profile = fs.mkdtempSync(path.join(os.tmpdir(), 'station-e2e-chromium-'));
  const context = await chromium.launchPersistentContext(profile, {
    executablePath: CHROMIUM, headless: true, args: CHROMIUM_ARGS,
    viewport: { width, height }, acceptDownloads: true,
  });
  const page = context.pages()[0] || await context.newPage();
  const errors = [];
  page.on('pageerror', (e) => errors.push(e.message));
  return {
    context, page, errors,
    async close() {
      await context.close();
      fs.rmSync(profile, { recursive: true, force: true });
    },
  };
}

/** The hip phantom CT (`station-ct phantom`, voxel `spacing` "x,y,z" mm) in a new temporary folder; its log in artifacts/NAME-phantom.log. */
export function makePhantom(name, spacing) {
  const dir = fs.mkdtempSync(path.join(os.tmpdir(), `station-e2e-${name}-`));
  const made = spawnSync(binary('station-ct'), ['phantom', '-o', dir, '--spacing', spacing], { encoding: 'utf8', timeout: 120000 });
  fs.writeFileSync(path.join(artifactsDir, `${name}-phantom.log`), `${made.stdout}\n${made.stderr}\n[exit ${made.status}]\n`);
  if (made.status !== 0) throw new Error(`station-ct phantom failed (exit ${made.status}): ${made.stderr}`);
  return dir;
}

/** Writes a tool set file: `tools` as [name, [[id, xyz], ...], extra fields]. Returns its path. */
export function writeToolSet(file, tools) {
  const tool = ([name, markers, extra]) => ({ name, markers: markers.map(([id, xyz]) => ({ id, xyz })), tip: [0, 0, 0], ...extra });
  fs.writeFileSync(file, JSON.stringify({ tools: tools.map(tool) }));
  return file;
}

/** A test file's end: no page errors, then the browser closed, the station stopped, the folders removed. */
export async function tearDown({ browser = null, station = null, dirs = [] } = {}) {
  try {
    if (browser) {
      const errors = [...browser.errors];
      await browser.close();
      if (errors.length) throw new Error(`page errors: ${errors.join('; ')}`);
    }
  } finally {
    if (station) await station.stop();
    for (const dir of dirs) if (dir) fs.rmSync(dir, { recursive: true, force: true });
  }
}

export async function screenshot(page, name) {
  const file = path.join(artifactsDir, `${name}.png`);
  await page.screenshot({ path: file });
  return file;
}

export { waitFor };
