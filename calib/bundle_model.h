// Parameter blocks and the Ceres reprojection residual shared by the frame,
// wand and intrinsics solvers: OpenCV's pinhole + Brown-Conrady model.
#pragma once

#include <ceres/rotation.h>
#include <ceres/solver.h>

#include <Eigen/Core>
#include <array>
#include <string>

#include "core/camera.h"
#include "core/rigid_transform.h"

namespace station::calib {

// What a nonlinear refinement reports (house style: every solver says
// whether it converged, how many iterations it took and where it ended).
struct SolverSummary {
  bool converged = false;
  int iterations = 0;
  double initial_rms_px = 0.0;
  double final_rms_px = 0.0;
  std::string message;
};

// Intrinsics as one Ceres block: fx, fy, cx, cy, skew, k1, k2, p1, p2, k3.
using IntrinsicsBlock = std::array<double, 10>;
// camera_from_world as one Ceres block: angle-axis rotation, then translation.
using PoseBlock = std::array<double, 6>;

// Solver settings of the calibration problems: `linear_solver`, at most
// `max_iterations`, and `tolerance` on both the cost and the parameters.
ceres::Solver::Options CalibrationSolverOptions(ceres::LinearSolverType linear_solver,
                                                int max_iterations, double tolerance);

IntrinsicsBlock ToBlock(const core::Intrinsics& intrinsics);
core::Intrinsics FromBlock(const IntrinsicsBlock& block, int width, int height);
PoseBlock ToBlock(const core::RigidTransform& camera_from_world);
core::RigidTransform FromBlock(const PoseBlock& block);

// Residual (projected - observed) in pixels of one world point seen by one
// camera. The projection is exactly core::Intrinsics::ProjectFromCamera
// (OpenCV's model, Brown 1966), so residuals agree with the core's.
struct ReprojectionResidual {
  explicit ReprojectionResidual(const Eigen::Vector2d& observed_px) : observed_px_(observed_px) {}

  template <typename T>
  bool operator()(const T* intrinsics, const T* pose, const T* point_in_world, T* residual) const {
    T p[3];
    ceres::AngleAxisRotatePoint(pose, point_in_world, p);
    p[0] += pose[3];
    p[1] += pose[4];
    p[2] += pose[5];
    // A point behind the camera cannot be projected; reject the step.
    if (p[2] <= T(1e-9)) return false;
    const T x = p[0] / p[2];
    const T y = p[1] / p[2];
    const T& k1 = intrinsics[5];
    const T& k2 = intrinsics[6];
    const T& p1 = intrinsics[7];
    const T& p2 = intrinsics[8];
    const T& k3 = intrinsics[9];
    const T r2 = x * x + y * y;
    const T radial = T(1.0) + r2 * (k1 + r2 * (k2 + r2 * k3));
    const T xd = x * radial + T(2.0) * p1 * x * y + p2 * (r2 + T(2.0) * x * x);
    const T yd = y * radial + p1 * (r2 + T(2.0) * y * y) + T(2.0) * p2 * x * y;
    residual[0] = intrinsics[0] * xd + intrinsics[4] * yd + intrinsics[2] - T(observed_px_.x());
    residual[1] = intrinsics[1] * yd + intrinsics[3] - T(observed_px_.y());
    return true;
  }

 private:
  Eigen::Vector2d observed_px_;
};

}  // namespace station::calib
