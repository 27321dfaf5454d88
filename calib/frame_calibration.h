// Camera calibration from the calibration frame (thesis Table 1): the
// thesis' DLT per camera, or, with known intrinsics, a pose per camera
// refined on the distorted reprojection error (spec section 5, `calib frame`).
#pragma once

#include <functional>
#include <map>
#include <string>
#include <vector>

#include "calib/bundle_model.h"
#include "core/files.h"
#include "core/result.h"

namespace station::calib {

struct FrameCalibrationOptions {
  // Huber loss scale: residuals above it count linearly, so one mislabelled
  // marker cannot drag a pose (Huber 1964; Triggs et al. 2000, sec. 6).
  double huber_px = 2.0;
  int max_iterations = 100;
  // Quality thresholds reported on the calibration card (no effect on the fit).
  double max_rms_px = 1.0;
  double max_reconstruction_rms_mm = 1.0;
  // Progress lines ("camera left: pose 0.31 px"); may be empty.
  std::function<void(const std::string&)> progress;

  core::Status Validate() const;
};

struct FrameCameraReport {
  std::string name;
  int points = 0;
  double rms_px = 0.0;
  std::map<int, double> residuals_px;  // by frame point id
  SolverSummary refinement;            // empty (iterations 0) for DLT cameras
};

struct FramePointError {
  int id = 0;
  int views = 0;
  double error_mm = 0.0;  // |triangulated - frame.json|
};

struct FrameCalibrationResult {
  core::Calibration calibration;
  bool used_intrinsics = false;
  std::vector<FrameCameraReport> cameras;     // input order
  std::vector<FramePointError> point_errors;  // frame points seen by >= 2 cameras
  double reconstruction_rms_mm = 0.0;
  double reconstruction_max_mm = 0.0;
};

// Calibrates each camera from its observations of the frame points.
// `intrinsics` is empty (DLT: each camera gets P) or holds one entry per
// observed camera, matched by name. Errors: fewer than 6 frame points seen by
// a camera, coplanar points, ids not in the frame, duplicate or unmatched
// camera names, image sizes that disagree.
core::Result<FrameCalibrationResult> CalibrateFromFrame(
    const core::PointSet& frame, const std::vector<core::PointObservations>& observations,
    const std::vector<core::CameraIntrinsicsFile>& intrinsics,
    const FrameCalibrationOptions& options = {});

// Pose of one camera with known intrinsics from >= 6 non-coplanar 3D-2D
// pairs (raw, distorted pixels): SQPnP (Terzakis & Lourakis 2020) on the
// undistorted points, then Ceres on the distorted reprojection error with a
// Huber loss. `summary` gets the refinement's figures.
core::Result<core::RigidTransform> EstimateCameraPose(
    const core::Intrinsics& intrinsics, const std::vector<Eigen::Vector3d>& points_in_world,
    const std::vector<Eigen::Vector2d>& pixels, const FrameCalibrationOptions& options,
    SolverSummary* summary);

}  // namespace station::calib
