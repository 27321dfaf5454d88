// Linear + Gauss-Newton triangulation (Hartley & Zisserman ch. 12).
#include "core/triangulation.h"

#include <Eigen/Dense>
#include <cmath>

namespace station::core {
namespace {

Eigen::Vector3d RayDirection(const Matrix34d& P, const Eigen::Vector2d& px) {
  // Back-projected direction M^-1 x (H&Z 6.2.2), up to sign.
  return (P.leftCols<3>().inverse() * px.homogeneous()).normalized();
}

double MaxRayAngleDeg(const std::vector<ViewObservation>& views) {
  double max_angle = 0;
  for (size_t i = 0; i < views.size(); ++i) {
    const Eigen::Vector3d di = RayDirection(views[i].P, views[i].pixel);
    for (size_t j = i + 1; j < views.size(); ++j) {
      const Eigen::Vector3d dj = RayDirection(views[j].P, views[j].pixel);
      const double c = std::min(1.0, std::abs(di.dot(dj)));
      max_angle = std::max(max_angle, std::acos(c) * 180.0 / M_PI);
    }
  }
  return max_angle;
}

}  // namespace

std::optional<Eigen::Vector3d> TriangulateLinear(const std::vector<ViewObservation>& views) {
  if (views.size() < 2) return std::nullopt;
  const auto n = static_cast<Eigen::Index>(views.size());
  Eigen::MatrixXd A(2 * n, 4);
  for (Eigen::Index i = 0; i < n; ++i) {
    const auto& v = views[static_cast<size_t>(i)];
    // Rows normalised so each view weighs alike whatever the scale of its P.
    Eigen::RowVector4d r0 = v.pixel.x() * v.P.row(2) - v.P.row(0);
    Eigen::RowVector4d r1 = v.pixel.y() * v.P.row(2) - v.P.row(1);
    A.row(2 * i) = r0 / r0.norm();
    A.row(2 * i + 1) = r1 / r1.norm();
  }
  Eigen::JacobiSVD<Eigen::MatrixXd> svd(A, Eigen::ComputeFullV);
  const Eigen::Vector4d X = svd.matrixV().col(3);
  if (std::abs(X.w()) < 1e-12) return std::nullopt;
  return Eigen::Vector3d(X.head<3>() / X.w());
}

std::optional<Triangulated> Triangulate(const std::vector<ViewObservation>& views,
                                        const TriangulationOptions& options) {
  if (views.size() < 2) return std::nullopt;
  if (MaxRayAngleDeg(views) < options.min_ray_angle_deg) return std::nullopt;
  auto linear = TriangulateLinear(views);
  if (!linear) return std::nullopt;
  Eigen::Vector3d X = *linear;

  const auto n = static_cast<Eigen::Index>(views.size());
  for (int iter = 0; iter < options.max_iterations; ++iter) {
    Eigen::MatrixXd J(2 * n, 3);
    Eigen::VectorXd r(2 * n);
    for (Eigen::Index i = 0; i < n; ++i) {
      const auto& v = views[static_cast<size_t>(i)];
      const Eigen::Vector3d h = v.P * X.homogeneous();
      if (h.z() <= 0) return std::nullopt;
      const Eigen::Vector2d proj = h.head<2>() / h.z();
      r.segment<2>(2 * i) = proj - v.pixel;
      // d(proj)/dX = (P_{0:1,0:2} - proj * P_{2,0:2}) / w
      J.block<2, 3>(2 * i, 0) = (v.P.block<2, 3>(0, 0) - proj * v.P.block<1, 3>(2, 0)) / h.z();
    }
    const Eigen::Vector3d step = (J.transpose() * J).ldlt().solve(-J.transpose() * r);
    if (!step.allFinite()) break;
    X += step;
    if (step.norm() < 1e-10 * (1.0 + X.norm())) break;
  }

  Triangulated out;
  out.point_in_world = X;
  double sum2 = 0;
  for (const auto& v : views) {
    const Eigen::Vector3d h = v.P * X.homogeneous();
    if (h.z() <= 0) return std::nullopt;
    const double e = (h.head<2>() / h.z() - v.pixel).norm();
    out.residuals_px.push_back(e);
    sum2 += e * e;
  }
  out.rms_px = std::sqrt(sum2 / static_cast<double>(views.size()));
  return out;
}

}  // namespace station::core
