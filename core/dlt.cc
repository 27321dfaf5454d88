// DLT calibration (Hartley & Zisserman, Multiple View Geometry, 2nd ed., ch. 7).
#include "core/dlt.h"

#include <Eigen/SVD>
#include <cmath>

namespace station::core {
namespace {

// Similarity that moves the centroid to the origin and scales the mean
// distance to sqrt(dim) (H&Z 4.4.4).
template <int Dim>
Eigen::Matrix<double, Dim + 1, Dim + 1> NormalisingTransform(
    const std::vector<Eigen::Matrix<double, Dim, 1>>& pts) {
  Eigen::Matrix<double, Dim, 1> centroid = Eigen::Matrix<double, Dim, 1>::Zero();
  for (const auto& p : pts) centroid += p;
  centroid /= static_cast<double>(pts.size());
  double mean_dist = 0;
  for (const auto& p : pts) mean_dist += (p - centroid).norm();
  mean_dist /= static_cast<double>(pts.size());
  const double s = mean_dist > 0 ? std::sqrt(static_cast<double>(Dim)) / mean_dist : 1.0;
  Eigen::Matrix<double, Dim + 1, Dim + 1> T = Eigen::Matrix<double, Dim + 1, Dim + 1>::Identity();
  T.template topLeftCorner<Dim, Dim>() *= s;
  T.template topRightCorner<Dim, 1>() = -s * centroid;
  return T;
}

}  // namespace

Status CheckNonCoplanar(const std::vector<Eigen::Vector3d>& points, double min_ratio) {
  if (points.size() < 4)
    return Fail("need at least 4 points to span 3D, got " + std::to_string(points.size()));
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (const auto& p : points) c += p;
  c /= static_cast<double>(points.size());
  Eigen::MatrixXd A(points.size(), 3);
  for (size_t i = 0; i < points.size(); ++i)
    A.row(static_cast<Eigen::Index>(i)) = (points[i] - c).transpose();
  const Eigen::Vector3d sv = Eigen::JacobiSVD<Eigen::MatrixXd>(A).singularValues();
  if (sv(0) <= 0) return Fail("all points coincide");
  if (sv(1) / sv(0) < min_ratio) return Fail("points are collinear: DLT needs non-coplanar points");
  if (sv(2) / sv(0) < min_ratio) return Fail("points are coplanar: DLT needs non-coplanar points");
  return OkStatus();
}

Result<DltResult> CalibrateDlt(const std::vector<Eigen::Vector3d>& X,
                               const std::vector<Eigen::Vector2d>& x) {
  if (X.size() != x.size()) {
    return Fail("DLT: " + std::to_string(X.size()) + " 3D points but " + std::to_string(x.size()) +
                " image points");
  }
  if (X.size() < 6) {
    return Fail("DLT needs at least 6 points, got " + std::to_string(X.size()));
  }
  STATION_RETURN_IF_ERROR(CheckNonCoplanar(X));
  for (size_t i = 0; i < X.size(); ++i) {
    if (!X[i].allFinite() || !x[i].allFinite())
      return Fail("DLT: point " + std::to_string(i) + " is not finite");
  }

  const Eigen::Matrix4d T3 = NormalisingTransform<3>(X);
  const Eigen::Matrix3d T2 = NormalisingTransform<2>(x);
  const auto n = static_cast<Eigen::Index>(X.size());
  Eigen::MatrixXd A(2 * n, 12);
  for (Eigen::Index i = 0; i < n; ++i) {
    const Eigen::Vector4d Xn = T3 * X[static_cast<size_t>(i)].homogeneous();
    const Eigen::Vector3d xn = T2 * x[static_cast<size_t>(i)].homogeneous();
    // H&Z eq. (7.2): two rows per correspondence.
    A.row(2 * i) << Eigen::RowVector4d::Zero(), -xn.z() * Xn.transpose(), xn.y() * Xn.transpose();
    A.row(2 * i + 1) << xn.z() * Xn.transpose(), Eigen::RowVector4d::Zero(),
        -xn.x() * Xn.transpose();
  }
  Eigen::JacobiSVD<Eigen::MatrixXd> svd(A, Eigen::ComputeFullV);
  const Eigen::VectorXd p = svd.matrixV().col(11);
  Matrix34d Pn;
  Pn << p.segment<4>(0).transpose(), p.segment<4>(4).transpose(), p.segment<4>(8).transpose();
  // Denormalise: P = T2^-1 Pn T3 (H&Z Alg. 7.1 step iii).
  Matrix34d P = T2.inverse() * Pn * T3;
  P /= P.block<1, 3>(2, 0).norm();
  if (P.leftCols<3>().determinant() < 0) P = -P;

  DltResult result;
  result.P = P;
  double sum2 = 0;
  for (Eigen::Index i = 0; i < n; ++i) {
    const Eigen::Vector3d h = P * X[static_cast<size_t>(i)].homogeneous();
    const double r = (h.hnormalized() - x[static_cast<size_t>(i)]).norm();
    result.residuals_px.push_back(r);
    sum2 += r * r;
  }
  result.rms_px = std::sqrt(sum2 / static_cast<double>(n));
  return result;
}

Result<DecomposedProjection> DecomposeProjection(const Matrix34d& P_in) {
  Matrix34d P = P_in;
  Eigen::Matrix3d M = P.leftCols<3>();
  if (std::abs(M.determinant()) < 1e-12 * std::pow(M.norm(), 3)) {
    return Fail("projection matrix is singular (camera at infinity)");
  }
  if (M.determinant() < 0) {
    P = -P;
    M = -M;
  }
  // RQ decomposition via QR of the row-reversed transpose.
  Eigen::Matrix3d flip;
  flip << 0, 0, 1, 0, 1, 0, 1, 0, 0;
  Eigen::HouseholderQR<Eigen::Matrix3d> qr((flip * M).transpose());
  Eigen::Matrix3d Q = qr.householderQ();
  Eigen::Matrix3d R = qr.matrixQR().triangularView<Eigen::Upper>();
  Eigen::Matrix3d K = flip * R.transpose() * flip;
  Eigen::Matrix3d rot = flip * Q.transpose();
  // Make K's diagonal positive (H&Z 6.2.4: K = K D, R = D R with D = diag(±1)).
  for (int i = 0; i < 3; ++i) {
    if (K(i, i) < 0) {
      K.col(i) *= -1;
      rot.row(i) *= -1;
    }
  }
  if (rot.determinant() < 0) return Fail("projection matrix decomposes to a reflection");
  const double scale = K(2, 2);
  DecomposedProjection out;
  out.K = K / scale;
  out.camera_from_world.rotation = rot;
  out.camera_from_world.translation = K.inverse() * P.col(3);
  return out;
}

}  // namespace station::core
