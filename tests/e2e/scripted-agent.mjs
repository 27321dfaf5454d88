// A scripted camera agent for the browser tests: one probe moving on a
// figure-eight IN THE WORLD FRAME, projected into every camera of the
// calibration (pinhole + Brown-Conrady distortion, spec section 4) and sent
// over /ws/agent as `hello` + `frame` messages on the server's clock.
//
// Used only when STATION_E2E_AGENT=scripted: the default harness runs
// `pi-agent --source sim:...`. It exists because a `sim:` source animates
// its probe relative to its own camera, so two sim agents show two different
// probes and the server cannot triangulate one (see docs/web.md).

import fs from 'node:fs';
import zlib from 'node:zlib';

const TOOL = [[1, [0, 126.617, 16.553]], [2, [0, 177.277, 16.553]], [3, [-29.88, 226.424, 16.553]], [4, [29.403, 262.097, 16.553]]];

function matVec(R, v) { return [0, 1, 2].map((i) => R[i][0] * v[0] + R[i][1] * v[1] + R[i][2] * v[2]); }
function rotX(a) { const c = Math.cos(a), s = Math.sin(a); return [[1, 0, 0], [0, c, -s], [0, s, c]]; }
function rotZ(a) { const c = Math.cos(a), s = Math.sin(a); return [[c, -s, 0], [s, c, 0], [0, 0, 1]]; }
function matMul(A, B) { return [0, 1, 2].map((i) => [0, 1, 2].map((j) => A[i][0] * B[0][j] + A[i][1] * B[1][j] + A[i][2] * B[2][j])); }

// The workspace centre: the point nearest to every camera's optical axis (least squares).
export function workspaceCentre(cameras) {
  const A = [[0, 0, 0], [0, 0, 0], [0, 0, 0]], b = [0, 0, 0];
  for (const cam of cameras) {
    const c = [0, 1, 2].map((j) => -(cam.R[0][j] * cam.t[0] + cam.R[1][j] * cam.t[1] + cam.R[2][j] * cam.t[2]));
    const d = [cam.R[2][0], cam.R[2][1], cam.R[2][2]];   // optical axis in world
    for (let i = 0; i < 3; i++) for (let j = 0; j < 3; j++) {
      const m = (i === j ? 1 : 0) - d[i] * d[j];
      A[i][j] += m;
      b[i] += m * c[j];
    }
  }
  const det = (M) => M[0][0] * (M[1][1] * M[2][2] - M[1][2] * M[2][1]) - M[0][1] * (M[1][0] * M[2][2] - M[1][2] * M[2][0]) + M[0][2] * (M[1][0] * M[2][1] - M[1][1] * M[2][0]);
  const D = det(A);
  return [0, 1, 2].map((k) => det(A.map((row, i) => row.map((v, j) => (j === k ? b[i] : v)))) / D);
}

/** World pose of the probe at time t (s): tip on a figure-eight around `centre`, shaft up (+z). */
export function probePose(t, centre = [0, 0, 0]) {
  const w = (2 * Math.PI) / 8;
  const tip = [centre[0] + 40 * Math.sin(w * t), centre[1] + 25 * Math.sin(2 * w * t), centre[2] - 40 + 8 * Math.sin(0.5 * w * t)];
  // Shaft (+y_tool) tilted up out of the workspace (+z world), markers facing the cameras.
  const R = matMul(rotZ(0.3 * Math.sin(w * t)), rotX(Math.PI / 2 + 0.25 * Math.sin(0.7 * w * t)));
  return { tip, R };
}

function projectCamera(cam, x) {
  const xc = matVec(cam.R, x).map((v, i) => v + cam.t[i]);
  if (xc[2] <= 0) return null;
  const a = xc[0] / xc[2], b = xc[1] / xc[2];
  const [k1 = 0, k2 = 0, p1 = 0, p2 = 0, k3 = 0] = cam.dist || [];
  const r2 = a * a + b * b;
  const radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2;
  const ad = a * radial + 2 * p1 * a * b + p2 * (r2 + 2 * a * a);
  const bd = b * radial + p1 * (r2 + 2 * b * b) + 2 * p2 * a * b;
  return [cam.K[0][0] * ad + cam.K[0][1] * bd + cam.K[0][2], cam.K[1][1] * bd + cam.K[1][2]];
}

/** The probe's markers in the world at a pose {tip, R}: [{id, xyz}]. */
export function probeMarkers({ tip, R }) {
  return TOOL.map(([id, m]) => ({ id, xyz: matVec(R, m).map((v, i) => v + tip[i]) }));
}

// A standard normal deviate (Box-Muller), for the centroid noise.
function gauss() {
  const u = 1 - Math.random(), v = Math.random();
  return Math.sqrt(-2 * Math.log(u)) * Math.cos(2 * Math.PI * v);
}

// ---- full-resolution stills of a chessboard (answers to the server's `still` requests) ----

const CRC_TABLE = Array.from({ length: 256 }, (_, n) => {
  let c = n;
  for (let k = 0; k < 8; k++) c = c & 1 ? 0xedb88320 ^ (c >>> 1) : c >>> 1;
  return c >>> 0;
});
function crc32(buf) {
  let c = 0xffffffff;
  for (const b of buf) c = CRC_TABLE[(c ^ b) & 0xff] ^ (c >>> 8);
  return (c ^ 0xffffffff) >>> 0;
}

/** An 8-bit greyscale PNG of `grey` (width x height bytes). */
export function encodePng(grey, width, height) {
  const chunk = (type, data) => {
    const out = Buffer.alloc(12 + data.length);
    out.writeUInt32BE(data.length, 0);
    out.write(type, 4, 'latin1');
    data.copy(out, 8);
    out.writeUInt32BE(crc32(out.subarray(4, 8 + data.length)), 8 + data.length);
    return out;
  };
  const ihdr = Buffer.alloc(13);
  ihdr.writeUInt32BE(width, 0);
  ihdr.writeUInt32BE(height, 4);
  ihdr[8] = 8; ihdr[9] = 0; ihdr[10] = 0; ihdr[11] = 0; ihdr[12] = 0;   // 8 bit, greyscale
  const raw = Buffer.alloc((width + 1) * height);
  for (let y = 0; y < height; y++) {
    raw[y * (width + 1)] = 0;   // filter: none
    grey.copy ? grey.copy(raw, y * (width + 1) + 1, y * width, (y + 1) * width)
      : raw.set(grey.subarray(y * width, (y + 1) * width), y * (width + 1) + 1);
  }
  return Buffer.concat([Buffer.from([0x89, 0x50, 0x4e, 0x47, 0x0d, 0x0a, 0x1a, 0x0a]),
    chunk('IHDR', ihdr), chunk('IDAT', zlib.deflateSync(raw, { level: 3 })), chunk('IEND', Buffer.alloc(0))]);
}

function rotY(a) { const c = Math.cos(a), s = Math.sin(a); return [[c, 0, s], [0, 1, 0], [-s, 0, c]]; }

/**
 * The k-th still of a chessboard (inner corners cols x rows, square mm) in
 * front of `cam`, rendered through its pinhole + distortion model with 2 x 2
 * supersampling: the board moves over a 3 x 3 grid of the image and tilts by
 * up to 30 degrees, so a dozen stills reach the image corners.
 */
export function renderBoardStill(cam, k, { cols = 9, rows = 6, square = 25 } = {}) {
  const W = cam.width, H = cam.height;
  const fx = cam.K[0][0], fy = cam.K[1][1], cx = cam.K[0][2], cy = cam.K[1][2], skew = cam.K[0][1] || 0;
  const [k1 = 0, k2 = 0, p1 = 0, p2 = 0, k3 = 0] = cam.dist || [];
  const z = 650;
  const gx = [-1, 0, 1][k % 3], gy = [-1, 0, 1][Math.floor(k / 3) % 3];
  const R = matMul(rotX(0.5 * Math.sin(1.7 * k + 0.3)), rotY(0.5 * Math.cos(1.3 * k)));
  const t = [gx * 0.27 * z * (W / fx), gy * 0.24 * z * (H / fy), z];
  const n = [R[0][2], R[1][2], R[2][2]];
  const nt = n[0] * t[0] + n[1] * t[1] + n[2] * t[2];
  const bw = (cols + 1) * square, bh = (rows + 1) * square;   // the squares; one white square of margin around
  // Only the board's bounding box is traced: its outline projected (distortion bends the edges).
  const camera = { ...cam, R: [[1, 0, 0], [0, 1, 0], [0, 0, 1]], t: [0, 0, 0] };
  let u0 = W, u1 = 0, v0 = H, v1 = 0;
  for (let i = 0; i <= 40; i++) {
    const f = i / 40;
    for (const [bx, by] of [[f * (bw + 2 * square), 0], [f * (bw + 2 * square), bh + 2 * square], [0, f * (bh + 2 * square)], [bw + 2 * square, f * (bh + 2 * square)]]) {
      const q = [bx - square - bw / 2, by - square - bh / 2];
      const p = projectCamera(camera, [0, 1, 2].map((r) => R[r][0] * q[0] + R[r][1] * q[1] + t[r]));
      if (!p) continue;
      u0 = Math.min(u0, p[0]); u1 = Math.max(u1, p[0]); v0 = Math.min(v0, p[1]); v1 = Math.max(v1, p[1]);
    }
  }
  const grey = Buffer.alloc(W * H, 90);   // background
  const vEnd = Math.min(H, Math.ceil(v1) + 3), uEnd = Math.min(W, Math.ceil(u1) + 3);
  const [[r00, r01], [r10, r11], [r20, r21]] = R;
  const [n0, n1, n2] = n, [t0, t1, t2] = t;
  for (let v = Math.max(0, Math.floor(v0) - 3); v < vEnd; v++) {
    for (let u = Math.max(0, Math.floor(u0) - 3); u < uEnd; u++) {
      let sum = 0;
      for (let sample = 0; sample < 4; sample++) {
        // Undistort the sub-pixel (fixed-point iteration), then meet the board's plane.
        const yd = (v + (sample & 1 ? 0.25 : -0.25) - cy) / fy, xd = (u + (sample & 2 ? 0.25 : -0.25) - cx - skew * yd) / fx;
        let x = xd, y = yd;
        for (let it = 0; it < 5; it++) {
          const r2 = x * x + y * y;
          const radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2;
          x = (xd - (2 * p1 * x * y + p2 * (r2 + 2 * x * x))) / radial;
          y = (yd - (p1 * (r2 + 2 * y * y) + 2 * p2 * x * y)) / radial;
        }
        const den = n0 * x + n1 * y + n2;
        let value = 90;
        if (den > 1e-9) {
          const s = nt / den;
          const q0 = s * x - t0, q1 = s * y - t1, q2 = s - t2;
          const bx = r00 * q0 + r10 * q1 + r20 * q2 + bw / 2;
          const by = r01 * q0 + r11 * q1 + r21 * q2 + bh / 2;
          if (bx >= -square && by >= -square && bx < bw + square && by < bh + square) {
            const inside = bx >= 0 && by >= 0 && bx < bw && by < bh;
            value = inside && (Math.floor(bx / square) + Math.floor(by / square)) % 2 === 0 ? 25 : 235;
          }
        }
        sum += value;
      }
      grey[v * W + u] = Math.round(sum / 4);
    }
  }
  return encodePng(grey, W, H);
}

/** What `cam` reports of world markers [{id, xyz}]: pixels with Gaussian noise (SD noisePx), those inside the image. */
export function observe(cam, world, noisePx = 0) {
  const markers = [];
  for (const { id, xyz } of world) {
    const p = projectCamera(cam, xyz);
    if (!p) continue;
    const u = p[0] + noisePx * gauss(), v = p[1] + noisePx * gauss();
    if (u >= 0 && v >= 0 && u <= cam.width - 1 && v <= cam.height - 1) markers.push({ id, u, v, area: 300 });
  }
  return markers;
}

/**
 * Starts one agent per camera; returns {stop(), setScene(fn)}. `poseAt(t,
 * centre)` gives the probe's world pose at t seconds (default: the
 * figure-eight of probePose). A scene `fn(t, centre, cameraName)` returning
 * world markers [{id, xyz}] replaces the probe (a wand, a frame, ...), also
 * while running. `noisePx` adds Gaussian centroid noise (SD, pixels). A
 * `still` request from the server is answered with a chessboard still
 * (`board`: {cols, rows, square} inner corners and mm; 9 x 6, 25 mm).
 * `timestamps` maps a camera to the hello's `timestamps` ("sensor" | "arrival").
 */
export function startScriptedAgents({ port, token, calibrationPath, fps = 30, poseAt = probePose, scene = null, noisePx = 0, board = undefined, timestamps = {} }) {
  const calibration = JSON.parse(fs.readFileSync(calibrationPath, 'utf8'));
  const sockets = [];
  const timers = [];
  const t0 = Date.now();
  const centre = workspaceCentre(calibration.cameras);
  let current = scene || ((t, c) => probeMarkers(poseAt(t, c)));
  for (const cam of calibration.cameras) {
    const ws = new WebSocket(`ws://127.0.0.1:${port}/ws/agent?token=${encodeURIComponent(token)}`);
    let offsetUs = 0, seq = 0;
    ws.onopen = () => {
      // `timestamps[camera]`: what the hello says of the capture times ("sensor" | "arrival"; unsaid by default).
      ws.send(JSON.stringify({ type: 'hello', camera: cam.name, width: cam.width, height: cam.height, fps, agent: 'e2e-scripted-agent/1.0',
        ...(timestamps[cam.name] ? { timestamps: timestamps[cam.name] } : {}) }));
      timers.push(setInterval(() => {
        const nowUs = Date.now() * 1000;
        const markers = observe(cam, current((Date.now() - t0) / 1000, centre, cam.name), noisePx);
        if (ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify({ type: 'frame', camera: cam.name, seq: seq++, t_us: nowUs + offsetUs, markers }));
      }, 1000 / fps));
    };
    let stills = 0;
    ws.onmessage = (e) => {
      const m = JSON.parse(e.data);
      if (m.type === 'still' && typeof m.upload === 'string') {
        // The server asks for a full-resolution still: a chessboard, uploaded with the agent token.
        const png = renderBoardStill(cam, stills++, board);
        fetch(`http://127.0.0.1:${port}${m.upload}`, { method: 'POST', headers: { Authorization: `Bearer ${token}`, 'Content-Type': 'image/png' }, body: png })
          .then((r) => { if (!r.ok) r.text().then((t) => console.error(`still upload ${r.status}: ${t}`)); })
          .catch((err) => console.error(`still upload failed: ${err.message}`));
      } else if (m.type === 'ping') {
        const agentUs = Date.now() * 1000;
        offsetUs = m.server_us - agentUs;   // server clock = ours + offset (loopback: no transit time to speak of)
        ws.send(JSON.stringify({ type: 'pong', server_us: m.server_us, agent_us: agentUs }));
      }
    };
    ws.onerror = () => {};
    sockets.push(ws);
  }
  return {
    centre,
    setScene(fn) { current = fn || ((t, c) => probeMarkers(poseAt(t, c))); },
    stop() {
      for (const t of timers) clearInterval(t);
      for (const ws of sockets) ws.close();
    },
  };
}
