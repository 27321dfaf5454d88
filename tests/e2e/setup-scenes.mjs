// What the scripted cameras see in the set-up browser test (setup.test.mjs):
// scenes for scripted-agent.mjs, world markers [{id, xyz}] at t seconds
// around the workspace centre c of the demo rig.

import fs from 'node:fs';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { probeMarkers } from './scripted-agent.mjs';

const repoRoot = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '..', '..');

export const WAND_MM = 250;

const rotX = (a) => [[1, 0, 0], [0, Math.cos(a), -Math.sin(a)], [0, Math.sin(a), Math.cos(a)]];
const rotY = (a) => [[Math.cos(a), 0, Math.sin(a)], [0, 1, 0], [-Math.sin(a), 0, Math.cos(a)]];
const mul = (A, B) => [0, 1, 2].map((i) => [0, 1, 2].map((j) => A[i][0] * B[0][j] + A[i][1] * B[1][j] + A[i][2] * B[2][j]));

/** A two-marker wand (ids 1 and 2, `length` mm apart) swept through a 300 x 200 x 140 mm box. */
export const wandOf = (length) => (t, c) => {
  const m = [c[0] + 150 * Math.sin(0.9 * t), c[1] + 100 * Math.sin(1.3 * t + 0.5), c[2] + 70 * Math.sin(0.7 * t + 1)];
  const az = 0.8 * t, el = 0.6 * Math.sin(0.5 * t);
  const d = [Math.cos(az) * Math.cos(el), Math.sin(az) * Math.cos(el), Math.sin(el)];
  return [{ id: 1, xyz: m.map((v, i) => v - (length / 2) * d[i]) }, { id: 2, xyz: m.map((v, i) => v + (length / 2) * d[i]) }];
};
/** The WAND_MM wand. */
export const wand = wandOf(WAND_MM);

export const FRAME = JSON.parse(fs.readFileSync(path.join(repoRoot, 'data', 'demo', 'frame.json'), 'utf8')).points;
/**
 * The calibration frame lying still. Each marker keeps its frame.json id:
 * the frame codec refuses two markers of one id in a frame message (at the
 * time of writing), though the real frame's markers are all one colour; the
 * labelling matches inter-point distances either way.
 */
export const frame = () => FRAME.map((p) => ({ id: p.id, xyz: p.xyz }));

export const DIVOT = (c) => [c[0], c[1], c[2] - 40];
/** The probe's tip in the divot, the shaft rocked about +-25 degrees in two directions. */
export const pivot = (t, c) => probeMarkers({ tip: DIVOT(c), R: mul(mul(rotX(0.45 * Math.sin(1.1 * t)), rotY(0.45 * Math.sin(0.7 * t + 0.3))), rotX(Math.PI / 2)) });
/** The probe lying still. */
export const rest = (t, c) => probeMarkers({ tip: DIVOT(c), R: mul(rotY(0.2), rotX(Math.PI / 2)) });
/** The tip touching the divot every 1.2 s, lifted 30 mm in between. */
export const touch = (t, c) => {
  const lift = 30 * Math.max(0, Math.sin((Math.PI * t) / 1.2));
  const d = DIVOT(c);
  return probeMarkers({ tip: [d[0], d[1], d[2] + lift], R: mul(rotY(0.15), rotX(Math.PI / 2)) });
};

