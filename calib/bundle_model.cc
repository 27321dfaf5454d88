// Conversions between core camera types and Ceres parameter blocks.
#include "calib/bundle_model.h"

namespace station::calib {

ceres::Solver::Options CalibrationSolverOptions(ceres::LinearSolverType linear_solver,
                                                int max_iterations, double tolerance) {
  ceres::Solver::Options options;
  options.linear_solver_type = linear_solver;
  options.max_num_iterations = max_iterations;
  options.function_tolerance = tolerance;
  options.parameter_tolerance = tolerance;
  return options;
}

IntrinsicsBlock ToBlock(const core::Intrinsics& in) {
  const core::Distortion& d = in.distortion;
  return {in.K(0, 0), in.K(1, 1), in.K(0, 2), in.K(1, 2), in.K(0, 1), d.k1, d.k2, d.p1, d.p2, d.k3};
}

core::Intrinsics FromBlock(const IntrinsicsBlock& b, int width, int height) {
  core::Intrinsics in;
  in.width = width;
  in.height = height;
  in.K << b[0], b[4], b[2], 0.0, b[1], b[3], 0.0, 0.0, 1.0;
  in.distortion = {b[5], b[6], b[7], b[8], b[9]};
  return in;
}

PoseBlock ToBlock(const core::RigidTransform& t) {
  PoseBlock b{};
  const Eigen::Matrix<double, 3, 3, Eigen::ColMajor> R = t.rotation;
  ceres::RotationMatrixToAngleAxis(R.data(), b.data());
  b[3] = t.translation.x();
  b[4] = t.translation.y();
  b[5] = t.translation.z();
  return b;
}

core::RigidTransform FromBlock(const PoseBlock& b) {
  core::RigidTransform t;
  Eigen::Matrix<double, 3, 3, Eigen::ColMajor> R;
  ceres::AngleAxisToRotationMatrix(b.data(), R.data());
  t.rotation = R;
  t.translation = Eigen::Vector3d(b[3], b[4], b[5]);
  return t;
}

}  // namespace station::calib
