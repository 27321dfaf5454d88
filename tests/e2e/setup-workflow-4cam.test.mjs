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
  // Issue 13's target for 4 cameras, asserted on the frame-independent
  // reading of the calibration made at 0.5 px (setup-workflow.mjs says why;
  // 0.124 mm in the run of 2026-12-17 23:41). At 0.5 px no reading meets it
  // on this rig: the per-pose Cramér-Rao floor of the path's poses is
  // 0.50 mm (docs/calibration.md).
  targetMm: 0.35,
  // Absolute at 0.5 px: 0.747, 0.760, 0.993 and 0.956 mm (23:41) in four runs.
  noisyMm: 1.5,
  // The same poses' tip path rigidly aligned to the truth's: 0.632 mm at 23:41.
  noisyAlignedMm: 1.0,
  // Without added noise, calibrated at 0.5 px, absolute: 0.705, 0.489 and
  // 0.741 mm (23:41) live in three runs (the world frame's +-0.5 mm ~0.3-0.45
  // mm of it); the bound leaves room for the run-to-run spread the 2-camera
  // test sees (0.28-1.07 mm).
  calibrationMm: 1.5,
  verify: false,
});
