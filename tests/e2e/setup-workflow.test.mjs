// The set-up workflow (setup-workflow.mjs) on the 2-camera demo rig
// (data/demo/calibration.json), with the on-site verification and a rollback.

import path from 'node:path';
import { repoRoot } from './harness.mjs';
import { defineSetupWorkflowTest } from './setup-workflow.mjs';

defineSetupWorkflowTest({
  name: 'setup-workflow',
  calibration: path.join(repoRoot, 'data', 'demo', 'calibration.json'),
  // Issue 13's target for 2 cameras, asserted on the frame-independent
  // reading of the calibration made at 0.5 px (setup-workflow.mjs says why;
  // 0.193 mm in the run of 2026-12-17 23:38). At 0.5 px no reading meets it
  // on this rig: the per-pose Cramér-Rao floor of the path's poses is
  // 0.84 mm, which the ML pose reaches (docs/calibration.md).
  targetMm: 0.6,
  // Absolute at 0.5 px: 0.89-1.35 mm in seven runs (1.221 mm at 23:38):
  // the per-pose floor (0.84 mm) plus the +-0.5 mm world frame (~0.37 mm at
  // best) and the pivot's tip (0.2-0.6 mm). Room for the runs' spread.
  noisyMm: 2.0,
  // The same poses' tip path rigidly aligned to the truth's (the world
  // frame's convention taken out): 0.864 mm at 23:38.
  noisyAlignedMm: 1.3,
  // The same calibration measured without added noise, absolute: its own
  // error, 0.28-1.07 mm in six runs (0.925 mm at 23:38; the pivot's tip
  // 0.24-0.58 mm and the +-0.5 mm frame ~0.4 mm).
  calibrationMm: 1.5,
  verify: true,
});
