// The set-up workflow (setup-workflow.mjs) on the recommended close rig
// with 4 cameras (data/demo/calibration-hip-4cam.json: 550 mm from a
// 250 mm hip-phantom workspace, f 1593 px, 62 deg; docs/calibration.md
// "The rig"), from no calibration to the probe's tip against the rendered
// truth, at 0.5 px centroid noise and a frame known to +-0.5 mm (uniform).

import path from 'node:path';
import { repoRoot } from './harness.mjs';
import { defineSetupWorkflowTest } from './setup-workflow.mjs';

defineSetupWorkflowTest({
  name: 'setup-workflow-hip-4cam',
  calibration: path.join(repoRoot, 'data', 'demo', 'calibration-hip-4cam.json'),
  // Issue 13's target for 4 cameras, asserted on the tip RMS at 0.5 px
  // itself, frame-independent (the tip path rigidly aligned to the truth's:
  // the world frame is a convention the CT registration, touched with the
  // same tracker, absorbs): 0.334 mm over 122 poses (2026-12-18 01:55; the
  // path's per-pose Cramér-Rao floor 0.295 mm, the ML pose 0.311 mm) and
  // 0.314 and 0.317 mm over 200-207 poses (01:58; 02:02 beside a full build).
  targetMm: 0.35,
  targetAtNoise: true,
  // Absolute at 0.5 px: 0.433, 0.434 and 0.382 mm (the +-0.5 mm frame's share
  // ~0.3 mm; 0.35 mm needs a better measured frame, docs/calibration.md).
  noisyMm: 0.8,
  // Without added noise, calibrated at 0.5 px, absolute: 0.264 and 0.299 mm
  // (the frame's share); frame-independent 0.020 and 0.031 mm.
  calibrationMm: 0.6,
  verify: false,
  // Spread through the 250 mm hip workspace: the random path's widest
  // axis covered 145-270 mm in the runs so far, depending on where in its slow
  // (0.05-0.25 Hz) sines the capture starts; 150 mm is the 500 mm demo
  // volume's figure.
  minSpanMm: 120,
  // The wand centred on the probe path's markers (setup-workflow-hip.test.mjs
  // says why). The agents render slower than the default 15 fps: four agents
  // rendering 1080p on a 2-core machine drop frames, and at 15 fps only 40
  // of 190 probe instants held all four cameras (the ML pose 23% above its
  // floor, 0.42 mm frame-independent), at 6 fps 97 of 130 (5% above). A
  // real rig has a Pi per camera and keeps every frame.
  sim: { wand: ',wand_centre=markers,fps=10', pivot: ',fps=10', probe: ',fps=6' },
  // 200 poses rather than 120: the RMS's spread over runs (~5%) against a
  // bound 5-10% above it.
  probeInstants: 200,
});
