// Levenberg-Marquardt pose on the reprojection error.
#include "core/reprojection_pose.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <utility>
#include <vector>

namespace station::core {
namespace {

using Matrix6d = Eigen::Matrix<double, 6, 6>;
using Vector6d = Eigen::Matrix<double, 6, 1>;

Eigen::Matrix3d Skew(const Eigen::Vector3d& a) {
  Eigen::Matrix3d s;
  s << 0, -a.z(), a.y(), a.z(), 0, -a.x(), -a.y(), a.x(), 0;
  return s;
}

// exp([w]x) R, t + v.
RigidTransform Perturbed(const RigidTransform& T, const Vector6d& step) {
  const Eigen::Vector3d w = step.head<3>();
  const double angle = w.norm();
  const Eigen::Matrix3d dr = angle > 0 ? Eigen::AngleAxisd(angle, w / angle).toRotationMatrix()
                                       : Eigen::Matrix3d::Identity();
  return {dr * T.rotation, T.translation + step.tail<3>()};
}

// Huber cost of one residual norm (px^2 units, 2 x rho) and its IRLS weight.
double HuberCost(double r, double k) { return k <= 0 || r <= k ? r * r : 2 * k * r - k * k; }
double HuberWeight(double r, double k) { return k <= 0 || r <= k ? 1.0 : k / r; }

struct Linearised {
  double cost = 0;  // sum of HuberCost; infinity with a point behind a camera
  double sum2 = 0;  // plain squared residuals
  Matrix6d JtWJ = Matrix6d::Zero();
  Vector6d JtWr = Vector6d::Zero();
  std::vector<double> residuals_px;
};

// The cost at T over the `used` views and their normal equations (each
// view's 2x6 Jacobian d proj / d(w, v) = dproj/dx [-[R p]x, I]); every
// view's residual.
Linearised Linearise(const std::vector<PoseView>& views, const std::vector<bool>& used,
                     const RigidTransform& T, double huber_px) {
  Linearised out;
  out.residuals_px.reserve(views.size());
  for (size_t i = 0; i < views.size(); ++i) {
    const PoseView& view = views[i];
    const Eigen::Vector3d rp = T.rotation * view.point_in_model;
    const Eigen::Vector3d h = view.P * (rp + T.translation).homogeneous();
    if (!(h.z() > 0)) {
      out.cost = std::numeric_limits<double>::infinity();
      return out;
    }
    const Eigen::Vector2d proj = h.head<2>() / h.z();
    const Eigen::Vector2d r = proj - view.ideal_px;
    const double norm = r.norm();
    out.residuals_px.push_back(norm);
    if (!used[i]) continue;
    out.cost += HuberCost(norm, huber_px);
    out.sum2 += norm * norm;
    const Eigen::Matrix<double, 2, 3> dproj =
        (view.P.block<2, 3>(0, 0) - proj * view.P.block<1, 3>(2, 0)) / h.z();
    Eigen::Matrix<double, 2, 6> J;
    J.leftCols<3>() = -dproj * Skew(rp);
    J.rightCols<3>() = dproj;
    const double w = HuberWeight(norm, huber_px);
    out.JtWJ += w * J.transpose() * J;
    out.JtWr += w * J.transpose() * r;
  }
  return out;
}

// The largest displacement (mm) a step gives a model point.
double StepMm(const std::vector<PoseView>& views, const RigidTransform& T, const Vector6d& step) {
  double worst = 0;
  for (const PoseView& view : views) {
    const Eigen::Vector3d rp = T.rotation * view.point_in_model;
    worst = std::max(worst, (step.head<3>().cross(rp) + step.tail<3>()).norm());
  }
  return worst;
}

double Rms(double sum2, size_t n) { return std::sqrt(sum2 / static_cast<double>(n)); }

// Levenberg-Marquardt from out.world_from_model over the `used` views;
// `current` is the linearisation there and is left at the result's.
void Minimise(const std::vector<PoseView>& views, const std::vector<bool>& used,
              const ReprojectionPoseOptions& options, Linearised& current, ReprojectionPose& out) {
  // Marquardt's damping, scaled to the problem: lambda x diag(J^T W J).
  double lambda = 1e-4;
  for (int iter = 0; iter < options.max_iterations; ++iter) {
    ++out.iterations;
    Matrix6d A = current.JtWJ;
    A.diagonal() *= 1.0 + lambda;
    const Vector6d step = A.ldlt().solve(-current.JtWr);
    if (!step.allFinite()) break;
    const RigidTransform next = Perturbed(out.world_from_model, step);
    Linearised trial = Linearise(views, used, next, options.huber_px);
    const double moved_mm = StepMm(views, out.world_from_model, step);
    if (trial.cost < current.cost) {
      out.world_from_model = next;
      current = std::move(trial);
      lambda = std::max(lambda / 10, 1e-9);
    } else {
      lambda *= 10;
    }
    if (moved_mm < options.step_tolerance_mm) {
      out.converged = true;
      break;
    }
  }
}

}  // namespace

Status ReprojectionPoseOptions::Validate() const {
  if (max_iterations < 1) return Fail("reprojection pose: max_iterations must be >= 1");
  if (!(huber_px >= 0)) return Fail("reprojection pose: huber_px must be >= 0 (0: no Huber loss)");
  if (!(outlier_px > 0)) return Fail("reprojection pose: outlier_px must be > 0");
  if (!(step_tolerance_mm > 0)) return Fail("reprojection pose: step_tolerance_mm must be > 0");
  return OkStatus();
}

Result<ReprojectionPose> RefinePoseOnReprojection(const std::vector<PoseView>& views,
                                                  const RigidTransform& initial,
                                                  const ReprojectionPoseOptions& options) {
  STATION_RETURN_IF_ERROR(options.Validate());
  if (views.size() < 3) {
    return Fail("reprojection pose: " + std::to_string(views.size()) +
                " views, at least 3 needed for 6 degrees of freedom");
  }
  ReprojectionPose out;
  out.world_from_model = initial;
  std::vector<bool> used(views.size(), true);
  Linearised current = Linearise(views, used, initial, options.huber_px);
  if (!std::isfinite(current.cost)) {
    return Fail("reprojection pose: a model point lies behind a camera at the initial pose");
  }
  out.initial_rms_px = Rms(current.sum2, views.size());
  Minimise(views, used, options, current, out);
  // A view the Huber solve leaves far off is a wrong blob: out, and solve on
  // (the Huber loss bounds its pull but still biases the pose by ~huber_px).
  int outliers = 0;
  for (size_t i = 0; i < views.size(); ++i) {
    if (current.residuals_px[i] > options.outlier_px) used[i] = false, ++outliers;
  }
  if (outliers > 0 && static_cast<int>(views.size()) - outliers >= 3) {
    out.outliers = outliers;
    current = Linearise(views, used, out.world_from_model, options.huber_px);
    out.converged = false;
    Minimise(views, used, options, current, out);
  } else {
    used.assign(views.size(), true);
  }
  out.used = used;
  out.final_rms_px = Rms(current.sum2, views.size() - static_cast<size_t>(out.outliers));
  out.residuals_px = current.residuals_px;
  out.information = current.JtWJ;
  // Undetermined directions (a single camera's collinear points, one ray):
  // the information's smallest eigenvalue against its largest.
  const Eigen::SelfAdjointEigenSolver<Matrix6d> eig(out.information);
  if (!(eig.eigenvalues()(0) > 1e-12 * eig.eigenvalues()(5))) {
    return Fail("reprojection pose: the views leave the pose undetermined (" +
                std::to_string(views.size()) + " views)");
  }
  return out;
}

Eigen::Matrix<double, 6, 6> PoseCovariance(const ReprojectionPose& pose, double sigma_px) {
  return sigma_px * sigma_px * pose.information.inverse();
}

Eigen::Matrix3d PointCovariance(const ReprojectionPose& pose,
                                const Eigen::Matrix<double, 6, 6>& covariance,
                                const Eigen::Vector3d& point_in_model) {
  Eigen::Matrix<double, 3, 6> J;
  J << -Skew(pose.world_from_model.rotation * point_in_model), Eigen::Matrix3d::Identity();
  return J * covariance * J.transpose();
}

}  // namespace station::core
