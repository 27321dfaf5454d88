// Camera projection and iterative undistortion.
#include "core/camera.h"

#include <cmath>

namespace station::core {

Eigen::Vector2d Distortion::Apply(const Eigen::Vector2d& n) const {
  // OpenCV's camera model (calib3d docs), after Brown (1966).
  const double x = n.x(), y = n.y();
  const double r2 = x * x + y * y;
  const double radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
  const double dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
  const double dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
  return {x * radial + dx, y * radial + dy};
}

std::optional<Eigen::Vector2d> Intrinsics::ProjectFromCamera(const Eigen::Vector3d& p) const {
  if (p.z() <= 1e-9) return std::nullopt;
  const Eigen::Vector2d d = distortion.Apply(Eigen::Vector2d(p.x() / p.z(), p.y() / p.z()));
  return Eigen::Vector2d(K(0, 0) * d.x() + K(0, 1) * d.y() + K(0, 2), K(1, 1) * d.y() + K(1, 2));
}

Result<Eigen::Vector2d> Intrinsics::UndistortToNormalised(const Eigen::Vector2d& px,
                                                          const UndistortOptions& options) const {
  const double fx = K(0, 0), fy = K(1, 1), cx = K(0, 2), cy = K(1, 2), skew = K(0, 1);
  const double yd = (px.y() - cy) / fy;
  const double xd = (px.x() - cx - skew * yd) / fx;
  const Eigen::Vector2d distorted(xd, yd);
  if (distortion.IsZero()) return distorted;
  // Fixed-point iteration x <- (x_d - tangential(x)) / radial(x), as OpenCV's
  // cvUndistortPointsInternal, but with a convergence check on the residual.
  Eigen::Vector2d x = distorted;
  for (int i = 0; i < options.max_iterations; ++i) {
    const double r2 = x.squaredNorm();
    const double radial = 1.0 + r2 * (distortion.k1 + r2 * (distortion.k2 + r2 * distortion.k3));
    if (radial <= 0.1) break;
    const double dx =
        2.0 * distortion.p1 * x.x() * x.y() + distortion.p2 * (r2 + 2.0 * x.x() * x.x());
    const double dy =
        distortion.p1 * (r2 + 2.0 * x.y() * x.y()) + 2.0 * distortion.p2 * x.x() * x.y();
    const Eigen::Vector2d next((xd - dx) / radial, (yd - dy) / radial);
    const double step2 = (next - x).squaredNorm();
    x = next;
    if (step2 < options.tolerance) break;
  }
  // Fixed-point iteration converges only linearly and can stall at strong
  // distortion: polish with Newton steps on the forward model.
  // A preimage with a non-positive radial factor lies beyond the fold of the
  // lens model: the ray is flipped and does not exist physically.
  auto physical = [&](const Eigen::Vector2d& p) {
    const double r2 = p.squaredNorm();
    return 1.0 + r2 * (distortion.k1 + r2 * (distortion.k2 + r2 * distortion.k3)) > 0.0;
  };
  for (int i = 0; i < options.max_iterations; ++i) {
    const Eigen::Vector2d r = distortion.Apply(x) - distorted;
    if (r.norm() * fx < 1e-9 && physical(x)) return x;
    constexpr double h = 1e-7;
    Eigen::Matrix2d J;
    J.col(0) = (distortion.Apply(x + Eigen::Vector2d(h, 0)) - distortion.Apply(x)) / h;
    J.col(1) = (distortion.Apply(x + Eigen::Vector2d(0, h)) - distortion.Apply(x)) / h;
    if (std::abs(J.determinant()) < 1e-12) break;
    x -= J.inverse() * r;
  }
  if ((distortion.Apply(x) - distorted).norm() * fx < 1e-3 && physical(x)) return x;
  return Fail("undistortion did not converge for pixel (" + std::to_string(px.x()) + ", " +
              std::to_string(px.y()) + ")");
}

Result<Eigen::Vector2d> Intrinsics::UndistortPixel(const Eigen::Vector2d& px,
                                                   const UndistortOptions& options) const {
  auto n = UndistortToNormalised(px, options);
  if (!n.ok()) return n.error();
  const Eigen::Vector3d h = K * Eigen::Vector3d(n->x(), n->y(), 1.0);
  return Eigen::Vector2d(h.x() / h.z(), h.y() / h.z());
}

Camera Camera::FromModel(std::string name, Intrinsics intrinsics, RigidTransform camera_from_world,
                         double rms_px) {
  Camera c;
  c.name_ = std::move(name);
  c.width_ = intrinsics.width;
  c.height_ = intrinsics.height;
  c.rms_px_ = rms_px;
  c.has_model_ = true;
  c.intrinsics_ = std::move(intrinsics);
  c.camera_from_world_ = camera_from_world;
  c.ideal_projection_ = c.intrinsics_.K * camera_from_world.Matrix3x4();
  return c;
}

Camera Camera::FromProjection(std::string name, int width, int height, const Matrix34d& P,
                              double rms_px) {
  Camera c;
  c.name_ = std::move(name);
  c.width_ = width;
  c.height_ = height;
  c.rms_px_ = rms_px;
  c.has_model_ = false;
  // Orient P so that points in front of the camera have positive depth w:
  // the sign of det(M) fixes which side is "front" (Hartley & Zisserman 6.2.3).
  c.ideal_projection_ = P.leftCols<3>().determinant() < 0 ? Matrix34d(-P) : P;
  return c;
}

const Intrinsics& Camera::intrinsics() const {
  STATION_CHECK(has_model_, "camera '" + name_ + "' has no intrinsic model (DLT only)");
  return intrinsics_;
}

const RigidTransform& Camera::camera_from_world() const {
  STATION_CHECK(has_model_, "camera '" + name_ + "' has no pose (DLT only)");
  return camera_from_world_;
}

std::optional<Eigen::Vector2d> Camera::Project(const Eigen::Vector3d& x) const {
  if (!has_model_) return ProjectWithMatrix(ideal_projection_, x);
  return intrinsics_.ProjectFromCamera(camera_from_world_ * x);
}

Result<Eigen::Vector2d> Camera::Undistort(const Eigen::Vector2d& raw_px) const {
  if (!has_model_) return raw_px;
  return intrinsics_.UndistortPixel(raw_px);
}

Eigen::Vector3d Camera::CentreInWorld() const {
  // The centre C solves P [C; 1] = 0 (Hartley & Zisserman 6.2.4).
  const Eigen::Matrix3d M = ideal_projection_.leftCols<3>();
  return -M.inverse() * ideal_projection_.col(3);
}

std::optional<Eigen::Vector2d> ProjectWithMatrix(const Matrix34d& P, const Eigen::Vector3d& x) {
  const Eigen::Vector3d h = P * x.homogeneous();
  if (!(h.z() > 1e-12 * P.row(2).norm())) return std::nullopt;
  return Eigen::Vector2d(h.x() / h.z(), h.y() / h.z());
}

}  // namespace station::core
