// The one synthetic tracking rig for tests and benchmarks: calibrated
// cameras on an arc around a 50 cm workspace (named presets for the
// modules' test set-ups), the thesis probe and calibration frame, scripted
// and random tool poses, noisy observations and recordings, and the
// Cramér-Rao floor of the tip error.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <map>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "core/camera.h"
#include "core/files.h"
#include "core/protocol.h"
#include "core/rigid_fit.h"
#include "core/rigid_transform.h"

namespace station::testing {

// ---- lenses (OpenCV k1, k2, p1, p2, k3) ----

// The Raspberry Pi Camera V2 at 1080p: moderate radial and tangential
// distortion. The default rig's lens.
core::Distortion PiCameraV2Distortion();

// A stronger lens (larger k1..k3 and tangential terms than
// PiCameraV2Distortion): the calib tests' intrinsics, frame and wand
// recoveries were tuned on it, so the calib rig keeps it.
core::Distortion CalibRigDistortion();

// A mild barrel lens (k1 < 0, no k3): the server tracking and end-to-end
// tests' tolerances were set on it, so the server rig keeps it.
core::Distortion ServerRigDistortion();

// 1920x1080, fx 1400 px, principal point off centre, CalibRigDistortion():
// the calib rig's cameras (and the calib tests' ground-truth intrinsics).
core::Intrinsics CalibRigIntrinsics();

// ---- rigs ----

// Centre of the 50 cm workspace (mm, world z up), around the thesis frame.
Eigen::Vector3d WorkspaceCentre();

// camera_from_world of a camera at `eye` looking at `target`, image x to
// the right and y down (OpenCV), `up` roughly up in the image.
core::RigidTransform LookAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target,
                            const Eigen::Vector3d& up = Eigen::Vector3d::UnitZ());

// Cameras on an arc about the workspace centre, all looking at it. The
// defaults are the station's default 2-camera rig (data/demo).
struct RigOptions {
  int num_cameras = 2;
  int width = 1920;
  int height = 1080;
  double focal_px = 1300.0;     // ~73 deg horizontal field of view at 1080p
  double distance_mm = 750.0;   // camera centre to workspace centre
  double elevation_deg = 35.0;  // cameras look down at the workspace
  double spread_deg = 90.0;     // azimuth between neighbouring cameras (< 0: clockwise)
  bool distortion = true;       // PiCameraV2Distortion()
  // Azimuth of the arc's middle, from world +x: -90 is in front of the
  // thesis frame (world -y), 90 behind it.
  double centre_azimuth_deg = -90.0;
  // Every camera's intrinsics; when set, width..focal_px and distortion are
  // not used. Unset: focal_px, principal point (3.5, -2.5) px off centre,
  // fy 0.2% above fx.
  std::optional<core::Intrinsics> intrinsics = std::nullopt;
  // Camera names; empty: left, right, top, back, cam5, cam6, ...
  std::vector<std::string> names = {};
  double rms_px = 0.0;  // the calibration RMS each camera reports
};

// The calib tests' rig: `num_cameras` cameras 1 m from the workspace centre
// behind the frame, 60 deg apart for two, spread over 200 deg for more,
// named cam0, cam1, ..., with CalibRigIntrinsics().
RigOptions CalibRigOptions(int num_cameras);
// Its cameras: MakeRig(CalibRigOptions(num_cameras)).cameras.
std::vector<core::Camera> CalibRigCameras(int num_cameras);

// The server tests' rig: `num_cameras` cameras 900 mm away, 60 deg apart,
// fx 1450 px centred, ServerRigDistortion(), calibration RMS 0.25 px,
// named left and right for two and cam0, cam1, ... otherwise.
RigOptions ServerRigOptions(int num_cameras = 2);

struct Rig {
  std::vector<core::Camera> cameras;
  Eigen::Vector3d workspace_centre = WorkspaceCentre();  // mm, near the thesis frame
  double workspace_mm = 500.0;                           // side of the cube
  core::ToolDefinition tool = core::ThesisProbe();
};

Rig MakeRig(const RigOptions& options = {});

// The calibration of a rig, as the station's calibration.json holds it.
core::Calibration RigCalibration(const Rig& rig);

// The thesis' 12-point calibration frame (Table 1), world mm.
core::PointSet ThesisFrame();

// ---- tool poses ----

// The rig with camera `camera` turned by `deg` about an oblique axis through
// its centre, as when it is bumped after calibration (the drift watch).
Rig BumpedCamera(const Rig& rig, size_t camera, double deg);

// A random probe pose whose marker centroid lies in the central `fraction`
// of the workspace cube, shaft pointing up (towards +z) within 35 deg.
core::RigidTransform RandomToolPose(const Rig& rig, std::mt19937& rng, double fraction = 0.8);

// Smooth scripted path of `rig.tool`: pose at `t_s` (a figure-eight of the
// tip, about 60 mm/s, with a slowly rocking shaft).
core::RigidTransform ScriptedProbePose(const Rig& rig, double t_s);

// `n` poses of `tool` pivoting about its tip resting at `pivot` (world mm):
// the shaft (tool +y) tilted from vertical by up to `max_tilt_deg` in random
// directions and spun about itself by up to +-`max_spin_deg`.
std::vector<core::RigidTransform> PivotToolPoses(const core::ToolDefinition& tool,
                                                 const Eigen::Vector3d& pivot, int n,
                                                 double max_tilt_deg, std::mt19937& rng,
                                                 double max_spin_deg = 17.0);

// ---- observations ----

// Raw pixels of world points (e.g. frame markers), each perturbed by
// isotropic Gaussian noise of `noise_px` per axis; points outside the image
// or behind the camera are left out.
std::map<int, Eigen::Vector2d> ObservePoints(const core::Camera& camera,
                                             const std::map<int, Eigen::Vector3d>& points,
                                             double noise_px, std::mt19937& rng);

// ObservePoints of `points` as the camera's observations file (.obs.json).
core::PointObservations ObservationsOf(const core::Camera& camera, const core::PointSet& points,
                                       double noise_px, std::mt19937& rng);

// Raw (distorted) pixels of the tool's markers in `camera` (ObservePoints).
std::map<int, Eigen::Vector2d> ObserveMarkers(const core::Camera& camera,
                                              const core::ToolDefinition& tool,
                                              const core::RigidTransform& world_from_tool,
                                              double noise_px, std::mt19937& rng);

// A frame message of camera `camera` seeing `rig.tool` at `world_from_tool`
// (ObserveMarkers; blob area 300 px).
core::FrameMessage ObserveFrame(const Rig& rig, size_t camera,
                                const core::RigidTransform& world_from_tool, int64_t seq,
                                int64_t t_us, double noise_px, std::mt19937& rng);

// A frame message of camera `camera` seeing several tools, tools[i] at
// world_from_tools[i] (blob area 300 px; tools may share marker ids). A
// marker behind another one is hidden: of two markers whose images lie
// within `occlusion_px` of each other, only the one nearer the camera is
// seen (0: none hidden), as when tools cross or touch.
core::FrameMessage ObserveTools(const Rig& rig, size_t camera,
                                const std::vector<core::ToolDefinition>& tools,
                                const std::vector<core::RigidTransform>& world_from_tools,
                                int64_t seq, int64_t t_us, double noise_px, std::mt19937& rng,
                                double occlusion_px = 0.0);

// Agent frame messages of `tool` at each of `poses` (one capture instant
// each, `period_us` apart; camera c captures c x 3 ms after the first, as
// free-running agents do), with the pixels of ObserveMarkers.
std::vector<core::FrameMessage> RecordTool(const Rig& rig, const core::ToolDefinition& tool,
                                           const std::vector<core::RigidTransform>& poses,
                                           double noise_px, std::mt19937& rng,
                                           int64_t period_us = 33'333);

// A recording of a two-marker wand (ids 1 and 2, `wand_mm` apart) waved
// through the workspace at 30 fps, camera c capturing 4c ms after camera 0,
// raw pixels with `noise_px` noise. `planar` keeps it in one horizontal
// plane (degenerate motion); only the first `visible_cameras` cameras (all
// when < 0) see it.
std::vector<core::FrameMessage> WandRecording(const std::vector<core::Camera>& cameras,
                                              double wand_mm, int instants, double noise_px,
                                              unsigned seed, bool planar = false,
                                              int visible_cameras = -1);

// ---- accuracy floor ----

// Cramér-Rao lower bound of the RMS tip error (mm) for pixel noise `noise_px`
// when every camera sees every marker: sqrt(trace(J_tip F^-1 J_tip^T)) with
// the Fisher information F = J^T J / sigma^2 of the 6-dof pose.
double TipErrorFloorMm(const std::vector<core::Camera>& cameras, const core::ToolDefinition& tool,
                       const core::RigidTransform& world_from_tool, double noise_px);

}  // namespace station::testing
