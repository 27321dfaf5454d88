// Maximum-likelihood pose of a rigid marker model from its 2-D views in any
// number of calibrated cameras: the 6-dof pose that minimises the (robust)
// reprojection error of every view, instead of triangulating each marker
// and fitting the model to the points (which weighs the poorly determined
// depth of a two-camera point like its well determined lateral position).
#pragma once

#include <Eigen/Core>
#include <vector>

#include "core/camera.h"
#include "core/result.h"
#include "core/rigid_transform.h"

namespace station::core {

// One camera's view of one model point: the camera's ideal projection
// (Camera::ideal_projection, for undistorted pixels), the point in the
// model's frame (mm) and its ideal (undistorted) pixel.
struct PoseView {
  Matrix34d P;
  Eigen::Vector3d point_in_model;
  Eigen::Vector2d ideal_px;
};

struct ReprojectionPoseOptions {
  int max_iterations = 20;  // Levenberg-Marquardt steps
  // Huber threshold on a view's residual norm (px): views beyond it weigh
  // huber_px / |r|, so one bad blob cannot drag the pose far (0: plain least
  // squares). 3 sigma of the 0.5 px centroid noise targets quote.
  double huber_px = 1.5;
  // After the Huber solve, views whose residual exceeds this are left out
  // and the solve goes on without them (when >= 3 views remain).
  double outlier_px = 4.0;
  // Stop when a step moves no point of the model by more than this (mm).
  double step_tolerance_mm = 1e-6;

  Status Validate() const;
};

struct ReprojectionPose {
  RigidTransform world_from_model;
  bool converged = false;  // a step below step_tolerance_mm was reached
  int iterations = 0;
  double initial_rms_px = 0;
  double final_rms_px = 0;
  std::vector<double> residuals_px;  // per view, input order
  std::vector<bool> used;            // per view: false for an outlier left out
  int outliers = 0;
  // Gauss-Newton information J^T W J (px^-2 omitted) of the perturbation
  // (w, v): world_from_model(w, v) = (exp([w]x) R, t + v). The pose's
  // covariance is sigma_px^2 x information^-1 (PoseCovariance).
  Eigen::Matrix<double, 6, 6> information = Eigen::Matrix<double, 6, 6>::Zero();
};

// Refines `initial` (e.g. the rigid fit to triangulated markers) by
// Levenberg-Marquardt on the Huber-weighted reprojection error of `views`
// (Hartley & Zisserman 2004, A6.2; the left-multiplied rotation increment as
// in Barfoot 2017, 7.1.9). Errors: fewer than 3 views, a model point behind
// a camera at `initial`, or views that leave the pose undetermined (all
// points on one ray, or collinear points in one camera). final_rms_px is
// over the views used.
Result<ReprojectionPose> RefinePoseOnReprojection(const std::vector<PoseView>& views,
                                                  const RigidTransform& initial,
                                                  const ReprojectionPoseOptions& options = {});

// sigma_px^2 x information^-1: the covariance of (w, v) for pixel noise of
// sigma_px per axis. Precondition: information is invertible (it is after a
// successful RefinePoseOnReprojection).
Eigen::Matrix<double, 6, 6> PoseCovariance(const ReprojectionPose& pose, double sigma_px);

// The covariance (mm^2) of the world position of a model point `p` (model
// frame), e.g. a tool's tip, from the pose covariance: dx/d(w, v) =
// [-[R p]x, I].
Eigen::Matrix3d PointCovariance(const ReprojectionPose& pose,
                                const Eigen::Matrix<double, 6, 6>& covariance,
                                const Eigen::Vector3d& point_in_model);

}  // namespace station::core
