// Small rigid-transform helpers for the browser tests: R row-major 3x3,
// T = {R, t}, points as [x, y, z], P a 3x4 projection matrix.

export const I3 = [[1, 0, 0], [0, 1, 0], [0, 0, 1]];
export const mv = (R, v) => [0, 1, 2].map((i) => R[i][0] * v[0] + R[i][1] * v[1] + R[i][2] * v[2]);
export const mm = (A, B) => [0, 1, 2].map((i) => [0, 1, 2].map((j) => A[i][0] * B[0][j] + A[i][1] * B[1][j] + A[i][2] * B[2][j]));
export const tr = (R) => [0, 1, 2].map((i) => [0, 1, 2].map((j) => R[j][i]));
export const apply = (T, x) => mv(T.R, x).map((v, i) => v + T.t[i]);
export const inverse = (T) => { const Rt = tr(T.R); return { R: Rt, t: mv(Rt, T.t).map((v) => -v) }; };
export const compose = (A, B) => ({ R: mm(A.R, B.R), t: apply(A, B.t) });   // A * B
export const rotX = (a) => [[1, 0, 0], [0, Math.cos(a), -Math.sin(a)], [0, Math.sin(a), Math.cos(a)]];
export const rotZ = (a) => [[Math.cos(a), -Math.sin(a), 0], [Math.sin(a), Math.cos(a), 0], [0, 0, 1]];
export const dist = (a, b) => Math.hypot(...a.map((v, i) => v - b[i]));
/** {R, t} from a 4x4 (or 3x4) row-major matrix. */
export const fromMatrix = (m) => ({ R: m.slice(0, 3).map((row) => row.slice(0, 3)), t: m.slice(0, 3).map((row) => row[3]) });

/** The pixel of world point `x` under the 3x4 projection `P`. */
export function project(P, x) {
  const h = [0, 1, 2].map((i) => P[i][0] * x[0] + P[i][1] * x[1] + P[i][2] * x[2] + P[i][3]);
  return [h[0] / h[2], h[1] / h[2]];
}
