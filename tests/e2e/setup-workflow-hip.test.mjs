// The set-up workflow (setup-workflow.mjs) on the recommended close rig
// (data/demo/calibration-hip.json: the demo rig's two cameras at 550 mm
// from a 250 mm hip-phantom workspace, f 1593 px, 62 deg; docs/calibration.md
// "The rig"), from no calibration to the probe's tip against the rendered
// truth, at 0.5 px centroid noise and a frame known to +-0.5 mm (uniform).

import path from 'node:path';
import { repoRoot } from './harness.mjs';
import { defineSetupWorkflowTest } from './setup-workflow.mjs';

defineSetupWorkflowTest({
  name: 'setup-workflow-hip',
  calibration: path.join(repoRoot, 'data', 'demo', 'calibration-hip.json'),
  // Issue 13's target for 2 cameras, asserted on the tip RMS at 0.5 px
  // itself, frame-independent (the tip path rigidly aligned to the truth's:
  // the world frame is a convention the CT registration, touched with the
  // same tracker, absorbs): 0.467, 0.521 and 0.503 mm in three runs (2026-12-18; the
  // path's per-pose Cramér-Rao floor 0.50 mm, the ML pose 0.52 mm).
  targetMm: 0.6,
  targetAtNoise: true,
  // Absolute at 0.5 px: 0.584 and 0.602 mm (rigid frame fit), 0.720 mm (the earlier
  // ML frame alignment); the +-0.5 mm frame costs 0.32-0.37 mm at best, so
  // the absolute reading meets 0.6 mm only in a good draw (docs/calibration.md).
  noisyMm: 1.0,
  // Without added noise, calibrated at 0.5 px, absolute: 0.410 and 0.501 mm
  // (the frame's share); frame-independent 0.057 and 0.037 mm.
  calibrationMm: 0.8,
  verify: false,
  // Spread through the 250 mm hip workspace: the random path's widest
  // axis covered 145-270 mm in the runs so far, depending on where in its slow
  // (0.05-0.25 Hz) sines the capture starts; 150 mm is the 500 mm demo
  // volume's figure.
  minSpanMm: 120,
  // The wand's centre on the probe path's markers, not the tool origin
  // (the tip, ~150 mm lower): at 550 mm the tip's offset takes the wand out
  // of one camera's view (10 of 1099 frames with both ends in view).
  sim: { wand: ',wand_centre=markers' },
});
