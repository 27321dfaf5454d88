// Tip offset of a tracked tool by pivot calibration (`calib pivot`): the tool
// is rotated about its tip resting in a divot, and the fixed point of all its
// poses is found by linear least squares with outlier rejection.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "core/files.h"
#include "core/protocol.h"
#include "core/result.h"
#include "core/rigid_fit.h"
#include "core/rigid_transform.h"

namespace station::calib {

struct PivotOptions {
  int min_poses = 10;              // after outlier rejection
  double min_rotation_deg = 15.0;  // largest angle between two used poses
  double outlier_factor = 3.0;     // drop poses with residual > factor x median
  double outlier_floor_mm = 0.05;  // ... but never below this (noise-free data)
  int max_outlier_rounds = 10;
  // Frames of different cameras within this of each other are one capture
  // instant; 0 = half the reference camera's median frame period.
  int64_t pair_tolerance_us = 0;
  core::ToolFitOptions fit;
  // Each instant's fitted pose refined to the maximum-likelihood pose on the
  // reprojection error of its views (core/reprojection_pose.h), with the
  // rotation covariance from that solve; false: the rigid fit's pose.
  bool refine_on_reprojection = true;
  double max_rmse_mm = 0.5;  // card threshold
  std::function<void(const std::string&)> progress;

  core::Status Validate() const;
};

// One tool pose of the recording, as triangulated and fitted.
struct PivotPose {
  int64_t t_us = 0;
  core::RigidTransform world_from_tool;
  double fit_rms_mm = 0.0;   // marker residual of FitTool
  double residual_mm = 0.0;  // |R t_tip + t - p_pivot| after the solve
  bool rejected = false;     // an outlier of the pivot fit
  // The fit's uncertainty, for SolvePivot's errors-in-variables correction
  // (PoseUncertainty): the centre of the markers it used (tool frame) and
  // the covariance (rad^2, tool frame) of its rotation error. Zero: the
  // rotation is taken as exact, the plain least squares.
  Eigen::Vector3d centroid_in_tool = Eigen::Vector3d::Zero();
  Eigen::Matrix3d rotation_cov = Eigen::Matrix3d::Zero();
};

// Sets pose.centroid_in_tool and pose.rotation_cov of a fit of `tool` that
// used `markers_used` with marker residual RMS `rms_mm`: isotropic marker
// noise of variance N rms^2 / (3N - 6) (the fit's 6 degrees of freedom)
// gives the rotation covariance sigma^2 (sum_j |m_j|^2 I - m_j m_j^T)^-1,
// m_j about the markers' centre. Fewer than 3 markers: left at zero.
void SetPoseUncertainty(const core::ToolDefinition& tool, const std::vector<int>& markers_used,
                        double rms_mm, PivotPose& pose);

// Pairs the recording's frames by capture time (reference: the calibration
// camera with the most frames), undistorts and triangulates every marker
// seen by >= 2 cameras and fits `tool` to them (its tip is not used), then
// (options.refine_on_reprojection) refines each fit on the reprojection
// error of the views of the markers it used.
// Errors: a frame naming a camera that is not in the calibration, fewer
// than 2 cameras in the recording, no pose that could be fitted.
core::Result<std::vector<PivotPose>> ToolPosesFromRecording(
    const std::vector<core::FrameMessage>& frames, const core::Calibration& calibration,
    const core::ToolDefinition& tool, const PivotOptions& options);

struct PivotResult {
  Eigen::Vector3d tip_in_tool = Eigen::Vector3d::Zero();
  Eigen::Vector3d pivot_in_world = Eigen::Vector3d::Zero();
  double rmse_mm = 0.0;  // over the used poses
  double max_residual_mm = 0.0;
  int poses_used = 0;
  int poses_rejected = 0;
  double rotation_spread_deg = 0.0;  // over the used poses
  std::vector<PivotPose> poses;      // all, with residual and rejected set
};

// Solves [R_i  -I] [t_tip; p_pivot] = -t_i in the least-squares sense over
// the poses (the standard pivot calibration, e.g. Yaniv 2015, "Which pivot
// calibration?", SPIE 9415), with the noisy rotations corrected for their
// errors-in-variables bias where the poses carry rotation_cov: the plain
// solve pulls the tip towards the markers by about |tip - centroid| x
// (rotation noise variance / the poses' rotation spread), 0.2-0.4 mm at
// 0.5 px on the demo rig. Each product of two different poses' rotations
// (and of a rotation with a position) uses R_i (I + D_i / 2), D_i = tr(C_i)
// I - C_i, an unbiased estimate of the true rotation to second order
// (E[R exp([d]x)] = R (I - D / 2)). Then keeps the poses whose residual is within
// options.outlier_factor x the median of the poses used and refits, until
// the set of used poses no longer changes.
// Errors: fewer than options.min_poses poses, less rotation than
// options.min_rotation_deg, or rotation about one axis only.
core::Result<PivotResult> SolvePivot(std::vector<PivotPose> poses, const PivotOptions& options);

// Largest rotation angle (deg) between any two of the poses.
double RotationSpreadDeg(const std::vector<const core::RigidTransform*>& poses);

}  // namespace station::calib
