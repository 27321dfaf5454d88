// Projection of tracked-tool geometry into a C-arm view: the 3x4 P of
// GET /api/views (world mm -> image pixels, OpenCV convention), quaternions
// [w, x, y, z] as the live poses carry them, and DICOM orientation letters.

/** Pixel (u, v) of world point x under P, or null when x lies at or behind the source. */
export function project(P, x) {
  const h0 = P[0][0] * x[0] + P[0][1] * x[1] + P[0][2] * x[2] + P[0][3];
  const h1 = P[1][0] * x[0] + P[1][1] * x[1] + P[1][2] * x[2] + P[1][3];
  const h2 = P[2][0] * x[0] + P[2][1] * x[1] + P[2][2] * x[2] + P[2][3];
  if (!(h2 > 1e-9) || !Number.isFinite(h0) || !Number.isFinite(h1)) return null;
  return [h0 / h2, h1 / h2];
}

/**
 * P * M for a 3x4 P and a 4x4 rigid M (row-major): the projection of points
 * given in M's source frame, e.g. P * views_from_world (reference.js).
 */
export function composeP(P, M) {
  return [0, 1, 2].map((i) => [0, 1, 2, 3].map((j) =>
    P[i][0] * M[0][j] + P[i][1] * M[1][j] + P[i][2] * M[2][j] + P[i][3] * M[3][j]));
}

/** Rotates v by the unit quaternion q = [w, x, y, z] (world_from_tool). */
export function rotate(q, v) {
  const [w, x, y, z] = q;
  // t = 2 q_vec x v; v' = v + w t + q_vec x t  (the usual two-cross-product form)
  const tx = 2 * (y * v[2] - z * v[1]);
  const ty = 2 * (z * v[0] - x * v[2]);
  const tz = 2 * (x * v[1] - y * v[0]);
  return [
    v[0] + w * tx + (y * tz - z * ty),
    v[1] + w * ty + (z * tx - x * tz),
    v[2] + w * tz + (x * ty - y * tx),
  ];
}

export function normalizeQuat(q) {
  const n = Math.hypot(q[0], q[1], q[2], q[3]) || 1;
  return [q[0] / n, q[1] / n, q[2] / n, q[3] / n];
}

export const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
export const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
export const scale = (a, s) => [a[0] * s, a[1] * s, a[2] * s];
export const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
export const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
export const norm = (a) => Math.hypot(a[0], a[1], a[2]);
export function unit(a) {
  const n = norm(a);
  return n > 0 ? scale(a, 1 / n) : [0, 0, 0];
}

function det3(m) {
  return m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) -
         m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0]) +
         m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
}

/** X-ray source (camera centre) of P: the point c with P [c, 1] = 0 (Cramer's rule on the 3x3 part). */
export function sourceOf(P) {
  const col = (j) => [P[0][j], P[1][j], P[2][j]];
  const c = [col(0), col(1), col(2), col(3)];
  const mat = (a, b, d) => [0, 1, 2].map((i) => [a[i], b[i], d[i]]);
  const D = -det3(mat(c[0], c[1], c[2]));
  if (Math.abs(D) < 1e-12) return null;
  return [det3(mat(c[1], c[2], c[3])) / D, -det3(mat(c[0], c[2], c[3])) / D, det3(mat(c[0], c[1], c[3])) / D];
}

// The thesis probe (spec section 4 tool.json): tip at the tool origin, the
// shaft runs towards marker 1. Only the fallback while GET /api/tools loads
// or when the server does not answer it: the tool in force comes from there.
export const PROBE = {
  name: 'probe',
  tip: [0, 0, 0],
  shaftEnd: [0, 126.617, 16.553],
  shaftDiameterMm: 4.0,
  // Drawn beyond marker 1 (2.5 x its distance): a real instrument leaves the field.
  shaftLengthMm: 2.5 * Math.hypot(126.617, 16.553),
  markers: [
    { id: 1, xyz: [0, 126.617, 16.553] }, { id: 2, xyz: [0, 177.277, 16.553] },
    { id: 3, xyz: [-29.88, 226.424, 16.553] }, { id: 4, xyz: [29.403, 262.097, 16.553] },
  ],
  shaftMarkerId: 1,
  fallback: true,
};

const isVec3 = (v) => Array.isArray(v) && v.length === 3 && v.every((x) => Number.isFinite(Number(x)));

/**
 * A tool of GET /api/tools ({name, markers:[{id,xyz}], tip, shaft:{axis,
 * length_mm, diameter_mm}, material}, tool frame, mm) as the drawing uses it.
 * Without a shaft the axis runs from the tip to the marker nearest to it (the
 * thesis probe's marker 1). Returns null when the entry has no usable tip.
 */
export function toolFromResource(t) {
  if (!t || typeof t !== 'object') return null;
  const tip = isVec3(t.tip) ? t.tip.map(Number) : null;
  if (!tip) return null;
  const markers = (Array.isArray(t.markers) ? t.markers : [])
    .filter((m) => m && isVec3(m.xyz)).map((m) => ({ id: m.id, xyz: m.xyz.map(Number) }));
  const nearest = markers.reduce((best, m) => (!best || norm(sub(m.xyz, tip)) < norm(sub(best.xyz, tip)) ? m : best), null);
  const shaft = t.shaft && typeof t.shaft === 'object' ? t.shaft : null;
  let axis = shaft && isVec3(shaft.axis) && norm(shaft.axis.map(Number)) > 0 ? unit(shaft.axis.map(Number)) : null;
  if (!axis && nearest && norm(sub(nearest.xyz, tip)) > 0) axis = unit(sub(nearest.xyz, tip));
  if (!axis) axis = [0, 1, 0];
  const toNearest = nearest ? Math.abs(dot(sub(nearest.xyz, tip), axis)) : 0;
  const length = Number(shaft?.length_mm);
  const shaftLengthMm = length > 0 ? length : toNearest > 0 ? 2.5 * toNearest : 300;
  const diameter = Number(shaft?.diameter_mm);
  return {
    name: String(t.name || 'tool'),
    tip,
    // A point on the axis (used to draw from the rotation), at the nearest marker's depth when known.
    shaftEnd: add(tip, scale(axis, toNearest > 0 ? toNearest : shaftLengthMm)),
    shaftDiameterMm: diameter > 0 ? diameter : PROBE.shaftDiameterMm,
    shaftLengthMm,
    markers,
    shaftMarkerId: nearest ? nearest.id : null,
    material: t.material ?? null,
    // "reference": the tool fixed to the phantom (not drawn on the image).
    role: t.role === 'reference' ? 'reference' : null,
    fallback: false,
  };
}

// The tools the server has in force, by name (GET /api/tools); empty until loaded.
const tools = new Map();

/** Replaces the known tools with the entries of a GET /api/tools answer; returns how many were usable. */
export function setTools(answer) {
  const list = Array.isArray(answer) ? answer : answer?.tools;
  tools.clear();
  for (const t of Array.isArray(list) ? list : []) {
    const tool = toolFromResource(t);
    if (tool && !tools.has(tool.name)) tools.set(tool.name, tool);
  }
  return tools.size;
}

/** The names of the tools the server has in force, in its order (empty until loaded). */
export function toolNames() {
  return [...tools.keys()];
}

/** The tool named `name` (a pose's `tool`), else the only / first tool the server has, else PROBE. */
export function toolFor(name) {
  if (name && tools.has(name)) return tools.get(name);
  if (!name || tools.size === 1) {
    const first = tools.values().next().value;
    if (first) return first;
  }
  return PROBE;
}

/**
 * Fetches GET /api/tools (public) into the known tools. Resolves to the
 * number of tools, or 0 when the route failed (PROBE then stays the shape).
 */
export async function loadTools(fetchFn = globalThis.fetch) {
  try {
    const res = await fetchFn('/api/tools');
    if (!res.ok) return 0;
    return setTools(await res.json());
  } catch {
    return 0;
  }
}

/**
 * The tool in world mm from a live pose: tip, the shaft's far end (drawn
 * length) and the axis. Uses the rotation when present, else the
 * triangulated markers (the tool's shaft marker when its id is known, else
 * the nearest marker). `tool` defaults to the pose's tool from GET /api/tools.
 */
export function toolInWorld(pose, tool = toolFor(pose?.tool)) {
  if (!pose || !pose.visible || !Array.isArray(pose.tip)) return null;
  const tip = pose.tip;
  let axis = null;
  if (Array.isArray(pose.rotation) && pose.rotation.length === 4) {
    const q = normalizeQuat(pose.rotation);
    axis = unit(rotate(q, sub(tool.shaftEnd, tool.tip)));
  } else if (Array.isArray(pose.markers) && pose.markers.length) {
    const ids = pose.marker_ids || [];
    const i = tool.shaftMarkerId === null ? -1 : ids.indexOf(tool.shaftMarkerId);
    const m = i >= 0 ? pose.markers[i]
                     : pose.markers.reduce((best, x) => (norm(sub(x, tip)) < norm(sub(best, tip)) ? x : best));
    if (norm(sub(m, tip)) > 0) axis = unit(sub(m, tip));
  }
  if (!axis) return { tip, end: null, axis: null, tool };
  return { tip, end: add(tip, scale(axis, tool.shaftLengthMm)), axis, tool };
}

/**
 * Shaft width in pixels at the tip: the projected distance across a
 * cylinder of the tool's diameter, perpendicular to the axis and the ray.
 */
export function shaftWidthPx(P, tipWorld, axis, diameterMm = PROBE.shaftDiameterMm) {
  const src = sourceOf(P);
  const ray = src ? unit(sub(tipWorld, src)) : [0, 0, 1];
  let n = cross(axis || [1, 0, 0], ray);
  if (norm(n) < 1e-6) n = cross([1, 0, 0], ray);
  n = unit(n);
  const a = project(P, add(tipWorld, scale(n, diameterMm / 2)));
  const b = project(P, sub(tipWorld, scale(n, diameterMm / 2)));
  if (!a || !b) return 3;
  return Math.hypot(a[0] - b[0], a[1] - b[1]);
}

// ---- C-arm angles in DICOM terms (PS3.3 C.8.7.5.1.2) ----

/** "LAO 30°  CRA 10°": orbital positive = LAO (detector to the patient's left), angular positive = CRA. */
export function angleReadout(angles) {
  const o = Number(angles?.orbital ?? 0);
  const a = Number(angles?.angular ?? 0);
  const r = (x) => Math.round(Math.abs(x));
  return `${o >= 0 ? 'LAO' : 'RAO'} ${r(o)}°  ${a >= 0 ? 'CRA' : 'CAU'} ${r(a)}°`;
}

// Image axes of a C-arm pose in patient LPS (ct/carm_geometry.h):
// u (right) = Rz(o) Rx(-a) (1,0,0), v (down) = Rz(o) Rx(-a) (0,0,-1).
function carmImageAxes(orbitalDeg, angularDeg) {
  const o = (orbitalDeg * Math.PI) / 180;
  const a = (angularDeg * Math.PI) / 180;
  const u = [Math.cos(o), Math.sin(o), 0];
  const v = [Math.sin(a) * Math.sin(o), -Math.sin(a) * Math.cos(o), -Math.cos(a)];
  return { u, v };
}

// The patient direction an LPS vector points to, as letters (DICOM style:
// the dominant axis first, a second one when it is more than ~20 degrees in).
function letters(vec) {
  const names = [['L', 'R'], ['P', 'A'], ['H', 'F']];
  const order = [0, 1, 2].sort((i, j) => Math.abs(vec[j]) - Math.abs(vec[i]));
  let s = '';
  for (const [k, i] of order.entries()) {
    if (k > 0 && Math.abs(vec[i]) < 0.35) break;
    if (k > 1) break;
    s += vec[i] >= 0 ? names[i][0] : names[i][1];
  }
  return s;
}

/** Letters for the image edges {left, right, top, bottom} of a view with DICOM angles. */
export function orientationLetters(angles) {
  const { u, v } = carmImageAxes(Number(angles?.orbital ?? 0), Number(angles?.angular ?? 0));
  return { right: letters(u), left: letters(scale(u, -1)), bottom: letters(v), top: letters(scale(v, -1)) };
}
