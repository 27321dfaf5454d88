// The thesis' reconstruction (Appendix B: two-view linear reconstruction from
// DLT matrices, Kabsch) and error statistics, shared by the benchmarks that
// compare against it.
#pragma once

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <vector>

#include "core/camera.h"
#include "core/rigid_transform.h"

namespace station::bench {

// Thesis eq. (4.6): with L1..L11 from the DLT (P normalised so P(2,3) = 1),
// solve the stacked 4x3 system for (x, y, z) by least squares.
inline Eigen::Vector3d ThesisReconstruct(const std::vector<core::Matrix34d>& Ps,
                                         const std::vector<Eigen::Vector2d>& uvs) {
  Eigen::MatrixXd A(2 * Ps.size(), 3);
  Eigen::VectorXd b(2 * Ps.size());
  for (size_t i = 0; i < Ps.size(); ++i) {
    const core::Matrix34d L = Ps[i] / Ps[i](2, 3);
    const double u = uvs[i].x(), v = uvs[i].y();
    const auto r = static_cast<Eigen::Index>(2 * i);
    A.row(r) << L(0, 0) - L(2, 0) * u, L(0, 1) - L(2, 1) * u, L(0, 2) - L(2, 2) * u;
    A.row(r + 1) << L(1, 0) - L(2, 0) * v, L(1, 1) - L(2, 1) * v, L(1, 2) - L(2, 2) * v;
    b(r) = u - L(0, 3);
    b(r + 1) = v - L(1, 3);
  }
  return A.colPivHouseholderQr().solve(b);
}

// Kabsch (1976) via SVD, as the thesis' Transformation.transformation_3d.
inline core::RigidTransform Kabsch(const std::vector<Eigen::Vector3d>& from,
                                   const std::vector<Eigen::Vector3d>& to) {
  Eigen::Vector3d cf = Eigen::Vector3d::Zero(), ct = Eigen::Vector3d::Zero();
  for (size_t i = 0; i < from.size(); ++i) {
    cf += from[i];
    ct += to[i];
  }
  cf /= static_cast<double>(from.size());
  ct /= static_cast<double>(to.size());
  Eigen::Matrix3d H = Eigen::Matrix3d::Zero();
  for (size_t i = 0; i < from.size(); ++i) H += (from[i] - cf) * (to[i] - ct).transpose();
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(H, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d R = svd.matrixV() * svd.matrixU().transpose();
  if (R.determinant() < 0) {
    Eigen::Matrix3d V = svd.matrixV();
    V.col(2) *= -1;
    R = V * svd.matrixU().transpose();
  }
  return {R, ct - R * cf};
}

// Tip errors (mm) of one method: RMS and 95th percentile.
struct Stats {
  std::vector<double> errors;
  void Add(double e) { errors.push_back(e); }
  double Rms() const {
    double s = 0;
    for (double e : errors) s += e * e;
    return errors.empty() ? NAN : std::sqrt(s / static_cast<double>(errors.size()));
  }
  double P95() const {
    if (errors.empty()) return NAN;
    std::vector<double> e = errors;
    std::sort(e.begin(), e.end());
    return e[static_cast<size_t>(0.95 * static_cast<double>(e.size() - 1))];
  }
};

}  // namespace station::bench
