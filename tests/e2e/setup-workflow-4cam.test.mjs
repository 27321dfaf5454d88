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
  // Issue 13's target for 4 cameras.
  targetMm: 0.35,
  noisyMm: 2.0,
  calibrationMm: 1.5,
  verify: false,
});
