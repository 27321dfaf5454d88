// The set-up workflow (setup-workflow.mjs) on the 2-camera demo rig
// (data/demo/calibration.json), with the on-site verification and a rollback.

import path from 'node:path';
import { repoRoot } from './harness.mjs';
import { defineSetupWorkflowTest } from './setup-workflow.mjs';

defineSetupWorkflowTest({
  name: 'setup-workflow',
  calibration: path.join(repoRoot, 'data', 'demo', 'calibration.json'),
  // Issue 13's target for 2 cameras (what this reaches: docs/calibration.md).
  targetMm: 0.6,
  // What the workflow reaches at 0.5 px (0.89-1.35 mm in six runs, the
  // last a clean-clone CI run): the per-pose noise floor alone, true cameras
  // and tip, is 0.82-0.88 mm on this 2-camera rig, above the target. The
  // bound leaves room over the runs' spread (each solve draws its own noise).
  noisyMm: 2.0,
  // The same calibration measured without added noise: its own error,
  // 0.28-1.07 mm in five runs (the pivot's tip 0.24-0.56 mm and the +-0.5 mm
  // frame ~0.4 mm). Without added noise throughout, the workflow meets the
  // target (0.53 mm).
  calibrationMm: 1.5,
  verify: true,
});
