// The re-solve of one camera's pose from live sightings of the tracked tool
// (its marker geometry is known) posed by the other cameras: what fixes a
// camera the drift watch flagged (drift_watch.h) without a new wand wave.
// Needs calib (EstimateCameraPose), hence a library of its own.
#pragma once

#include <Eigen/Core>
#include <deque>
#include <map>
#include <vector>

#include "calib/frame_calibration.h"
#include "core/camera.h"
#include "core/result.h"
#include "core/rigid_fit.h"
#include "server/tracking/pose_estimator.h"
#include "server/tracking/synchroniser.h"

namespace station::server::tracking {

// One instant of the tool seen by the camera to re-solve: the tool's pose
// from the other cameras and the camera's raw (distorted) marker centroids.
struct ToolSighting {
  core::RigidTransform world_from_tool;
  std::map<int, Eigen::Vector2d> raw_px;  // by marker id
};

// One instant of the tool seen by both cameras of a 2-camera rig (the
// other camera alone poses it: camera_resolve_pair.h): raw (distorted)
// centroids by marker id, ids each camera saw exactly once.
struct PairSighting {
  std::map<int, Eigen::Vector2d> reference_px;
  std::map<int, Eigen::Vector2d> resolve_px;
};

struct CameraResolveOptions {
  int min_sightings = 20;
  // Points (marker views) needed: each gives 2 equations for 6 unknowns,
  // and many poses spread them out of any one plane.
  int min_points = 60;
  calib::FrameCalibrationOptions pose;  // the Huber scale of the refinement

  core::Status Validate() const;
};

struct CameraResolveResult {
  core::Camera camera;  // same name and intrinsics, the new pose
  int points = 0;
  double rms_before_px = 0;  // of the sightings under the old pose
  double rms_after_px = 0;
  double rotation_change_deg = 0;
  double centre_change_mm = 0;
};

// The pose of `camera` (a full model: has_model()) that best reprojects the
// tool's markers, placed by `sightings`, onto its centroids: world points =
// world_from_tool x marker, pixels = raw_px, solved by
// calib::EstimateCameraPose (SQPnP, then a Huber-robust refinement). The
// result's rms_px is the larger of the old calibration RMS and the
// re-solve's. Errors: a camera without a lens model, too few sightings or
// points, points in one plane, or a pose that does not converge.
core::Result<CameraResolveResult> ResolveCameraPose(const core::Camera& camera,
                                                    const core::ToolDefinition& tool,
                                                    const std::vector<ToolSighting>& sightings,
                                                    const CameraResolveOptions& options = {});

// Gathers sightings for one camera from live frame sets: poses the tool from
// every other camera (unfiltered) and keeps the camera's centroids of the
// marker ids it saw exactly once. With 2 cameras it keeps both cameras'
// centroids instead (PairSighting) and solves with
// ResolveCameraPoseFromPair. Holds the newest `max_sightings`. Not
// thread-safe.
class CameraResolveCollector {
 public:
  CameraResolveCollector(const std::vector<core::Camera>& cameras, core::ToolDefinition tool,
                         size_t camera_index, PoseEstimatorOptions options = {},
                         size_t max_sightings = 1000);

  // True when the set gave a sighting.
  bool Add(const FrameSet& set);
  const std::deque<ToolSighting>& sightings() const { return sightings_; }
  const std::deque<PairSighting>& pair_sightings() const { return pairs_; }
  // Instants kept, of either kind.
  size_t size() const { return sightings_.size() + pairs_.size(); }
  core::Result<CameraResolveResult> Solve(const CameraResolveOptions& options = {}) const;

 private:
  bool AddPair(const FrameSet& set);

  core::Camera camera_;
  std::vector<core::Camera> cameras_;
  core::ToolDefinition tool_;
  size_t camera_index_;
  PoseEstimator estimator_;
  size_t max_sightings_;
  std::deque<ToolSighting> sightings_;
  std::deque<PairSighting> pairs_;
};

}  // namespace station::server::tracking
