// Paired-point registration and Fitzpatrick's TRE prediction.
#include "core/registration.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <set>

#include "core/rigid_fit.h"

namespace station::core {

namespace {

// RMS distance of the points from their principal line, and along it: from
// the eigenvalues (ascending) of their covariance about the centroid.
struct LineSpread {
  double off_line_rms;
  double along_line_rms;
};
// Sum of (p - c)(p - c)^T over the points, c their centroid.
Eigen::Matrix3d Scatter(const std::vector<Eigen::Vector3d>& points, Eigen::Vector3d* centroid) {
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (const auto& p : points) c += p;
  c /= static_cast<double>(points.size());
  Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
  for (const auto& p : points) scatter += (p - c) * (p - c).transpose();
  if (centroid) *centroid = c;
  return scatter;
}

LineSpread SpreadAboutLine(const std::vector<Eigen::Vector3d>& points) {
  const Eigen::Matrix3d cov = Scatter(points, nullptr) / static_cast<double>(points.size());
  const Eigen::Vector3d ev =
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(cov).eigenvalues().cwiseMax(0.0);
  return {std::sqrt(ev(0) + ev(1)), std::sqrt(ev(2))};
}

}  // namespace

Result<Registration> RegisterPairedPoints(const std::vector<PairedPoint>& points) {
  if (points.size() < 3) {
    return Fail("registration needs at least 3 paired points, got " +
                std::to_string(points.size()));
  }
  std::set<int> ids;
  std::vector<Eigen::Vector3d> fixed, moving;
  for (const auto& p : points) {
    if (!ids.insert(p.id).second)
      return Fail("registration: duplicate point id " + std::to_string(p.id));
    fixed.push_back(p.ct);
    moving.push_back(p.world);
  }
  // Nearly collinear fiducials leave the rotation about their line poorly
  // determined (a tiny tip error swings it): refuse them in either frame.
  for (const auto* set : {&fixed, &moving}) {
    const LineSpread spread = SpreadAboutLine(*set);
    const double off_line = spread.off_line_rms;
    if (off_line < std::max(1.0, 0.05 * spread.along_line_rms)) {
      char text[200];
      std::snprintf(text, sizeof text,
                    "registration: the %s points are (nearly) collinear, %.2f mm RMS off their "
                    "line: use fiducials spread in two directions",
                    set == &fixed ? "fixed (CT)" : "moving (world)", off_line);
      return Fail(text);
    }
  }
  auto t = FitRigidTransform(moving, fixed);
  if (!t.ok()) return Fail("registration: " + t.error().message);
  Registration out;
  out.ct_from_world = *t;
  double sum2 = 0;
  for (size_t i = 0; i < points.size(); ++i) {
    const double e = (*t * moving[i] - fixed[i]).norm();
    out.points.push_back({points[i].id, fixed[i], moving[i], e});
    sum2 += e * e;
  }
  out.fre_mm = std::sqrt(sum2 / static_cast<double>(points.size()));
  return out;
}

double PredictedTreMm(const std::vector<Eigen::Vector3d>& fiducials, double fle_mm,
                      const Eigen::Vector3d& target) {
  const auto n = static_cast<double>(fiducials.size());
  Eigen::Vector3d c;
  const Eigen::Matrix3d cov = Scatter(fiducials, &c);
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
  const Eigen::Matrix3d axes = eig.eigenvectors();
  double sum = 0;
  for (int k = 0; k < 3; ++k) {
    const Eigen::Vector3d a = axes.col(k);
    // Squared distance of a point from the principal axis through c along a.
    auto dist2 = [&](const Eigen::Vector3d& p) {
      const Eigen::Vector3d d = p - c;
      return d.squaredNorm() - std::pow(d.dot(a), 2);
    };
    double f2 = 0;
    for (const auto& f : fiducials) f2 += dist2(f);
    f2 /= n;
    if (f2 > 0) sum += dist2(target) / f2;
  }
  return std::sqrt(fle_mm * fle_mm / n * (1.0 + sum / 3.0));
}

double EstimateFleFromFre(double fre_mm, size_t n) {
  if (n < 3) return 0.0;
  return fre_mm / std::sqrt(1.0 - 2.0 / static_cast<double>(n));
}

}  // namespace station::core
