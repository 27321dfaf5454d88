// The set-up workflow (setup-workflow.mjs) on a 4-camera rig
// (data/demo/calibration-4cam.json: the demo rig's two cameras and their
// mirror images across the workspace, all four looking at the frame from
// 35 degrees above it), from no calibration to the probe's tip against the
// rendered truth. The verification and rollback are the 2-camera test's.

import path from 'node:path';
import { repoRoot } from './harness.mjs';
import { defineSetupWorkflowTest } from './setup-workflow.mjs';

defineSetupWorkflowTest({
  name: 'setup-workflow-4cam',
  calibration: path.join(repoRoot, 'data', 'demo', 'calibration-4cam.json'),
  // Issue 13's target for 4 cameras (what this reaches: docs/calibration.md).
  targetMm: 0.35,
  // At 0.5 px: 0.747, 0.760 and 0.993 mm in three runs; the per-pose noise floor
  // alone, true cameras and tip, is 0.57 mm on this rig, above the target.
  noisyMm: 1.5,
  // Without added noise, calibrated at 0.5 px: 0.705 and 0.489 mm live
  // in two runs (the budget on the first's recording: 0.337 mm, the world frame's
  // +-0.5 mm ~0.4 mm of it); the bound leaves room for the run-to-run
  // spread the 2-camera test sees (0.28-1.07 mm).
  calibrationMm: 1.5,
  verify: false,
});
