// A small synthetic tracking rig for the server's tests and benchmark:
// cameras on an arc around a 50 cm workspace, the thesis probe moving on a
// scripted path, noisy raw-pixel observations, and the Cramér-Rao floor of
// the tip error.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include "core/camera.h"
#include "core/files.h"
#include "core/protocol.h"
#include "core/rigid_fit.h"
#include "core/rigid_transform.h"
#include "tests/support/synthetic_rig.h"  // TipErrorFloorMm

namespace station::testing {

struct ServerRigOptions {
  int num_cameras = 2;
  int width = 1920;
  int height = 1080;
  double focal_px = 1450.0;
  double distance_mm = 900.0;   // camera centre to workspace centre
  double elevation_deg = 35.0;  // looking down at the workspace
  double spread_deg = 60.0;     // azimuth between neighbouring cameras
  bool distortion = true;       // moderate barrel, as a Pi camera lens
};

struct ServerRig {
  std::vector<core::Camera> cameras;
  Eigen::Vector3d workspace_centre{270.0, -20.0, 30.0};
  core::ToolDefinition tool;
};

ServerRig MakeServerRig(const ServerRigOptions& options = {});
core::Calibration ServerRigCalibration(const ServerRig& rig);

// Smooth scripted probe path: pose at `t_s` (a figure-eight of the tip, about
// 60 mm/s, with a slowly rocking shaft).
core::RigidTransform ScriptedProbePose(const ServerRig& rig, double t_s);

// A frame message of camera `camera` seeing the tool at `world_from_tool`,
// raw pixels with Gaussian noise of `noise_px` per axis; markers outside the
// image are left out.
core::FrameMessage ObserveFrame(const ServerRig& rig, size_t camera,
                                const core::RigidTransform& world_from_tool, int64_t seq,
                                int64_t t_us, double noise_px, std::mt19937& rng);

}  // namespace station::testing
