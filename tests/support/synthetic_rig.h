// A synthetic tracking rig for tests and benchmarks: calibrated cameras around
// a 50 cm workspace, the thesis probe and calibration frame, noisy
// observations, and the Cramér-Rao floor of the tip error.
#pragma once

#include <Eigen/Core>
#include <map>
#include <random>
#include <vector>

#include "core/camera.h"
#include "core/files.h"
#include "core/rigid_fit.h"
#include "core/rigid_transform.h"

namespace station::testing {

struct RigOptions {
  int num_cameras = 2;
  int width = 1920;
  int height = 1080;
  double focal_px = 1300.0;     // ~73 deg horizontal field of view at 1080p
  double distance_mm = 750.0;   // camera centre to workspace centre
  double elevation_deg = 35.0;  // cameras look down at the workspace
  double spread_deg = 90.0;     // azimuth between neighbouring cameras
  bool distortion = true;       // Pi Camera V2-like lens distortion
};

struct Rig {
  std::vector<core::Camera> cameras;
  Eigen::Vector3d workspace_centre{270.0, -20.0, 30.0};  // mm, near the thesis frame
  double workspace_mm = 500.0;                           // side of the cube
};

// Pi Camera V2-like distortion (moderate barrel).
core::Distortion PiCameraV2Distortion();

// Cameras on an arc around the workspace centre, all looking at it, z up.
Rig MakeRig(const RigOptions& options = {});

// The calibration of a rig, as the station's calibration.json holds it.
core::Calibration RigCalibration(const Rig& rig);

// The thesis' 12-point calibration frame (Table 1), world mm.
core::PointSet ThesisFrame();

// A random probe pose whose marker centroid lies in the central `fraction`
// of the workspace cube, shaft pointing up (towards +z) within 35 deg.
core::RigidTransform RandomToolPose(const Rig& rig, std::mt19937& rng, double fraction = 0.8);

// A smooth scripted path: pose at time t (s), a figure-eight of the tip
// through the workspace with a slowly rocking shaft.
core::RigidTransform ScriptedToolPose(const Rig& rig, double t_s);

// Raw (distorted) pixels of the tool's markers in `camera`, each perturbed by
// isotropic Gaussian noise of `noise_px` per axis; markers outside the image or
// behind the camera are left out.
std::map<int, Eigen::Vector2d> ObserveMarkers(const core::Camera& camera,
                                              const core::ToolDefinition& tool,
                                              const core::RigidTransform& world_from_tool,
                                              double noise_px, std::mt19937& rng);

// Raw pixels of world points (e.g. frame markers) with noise.
std::map<int, Eigen::Vector2d> ObservePoints(const core::Camera& camera,
                                             const std::map<int, Eigen::Vector3d>& points,
                                             double noise_px, std::mt19937& rng);

// Cramér-Rao lower bound of the RMS tip error (mm) for pixel noise `noise_px`
// when every camera sees every marker: sqrt(trace(J_tip F^-1 J_tip^T)) with
// the Fisher information F = J^T J / sigma^2 of the 6-dof pose.
double TipErrorFloorMm(const std::vector<core::Camera>& cameras, const core::ToolDefinition& tool,
                       const core::RigidTransform& world_from_tool, double noise_px);

}  // namespace station::testing
