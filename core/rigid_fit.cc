// Tool rigid fit with one-marker outlier rejection.
#include "core/rigid_fit.h"

#include <Eigen/Geometry>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>

namespace station::core {

ToolDefinition ThesisProbe() {
  ToolDefinition t;
  t.name = "probe";
  t.markers_in_tool = {{1, {0.0, 126.617, 16.553}},
                       {2, {0.0, 177.277, 16.553}},
                       {3, {-29.88, 226.424, 16.553}},
                       {4, {29.403, 262.097, 16.553}}};
  t.tip_in_tool = Eigen::Vector3d::Zero();
  return t;
}

ToolDefinition DemoScope() {
  ToolDefinition t;
  t.name = "scope";
  t.markers_in_tool = {{1, {0.0, 95.0, 12.0}},
                       {2, {38.0, 118.0, 12.0}},
                       {3, {-34.0, 150.0, 12.0}},
                       {4, {22.0, 192.0, 42.0}}};
  t.tip_in_tool = Eigen::Vector3d::Zero();
  t.shaft = ToolShaft{Eigen::Vector3d::UnitY(), 95.0, 4.0};
  t.material = "steel";
  return t;
}

ToolDefinition DemoReference() {
  ToolDefinition t;
  t.name = "reference";
  t.markers_in_tool = {{1, {0.0, 0.0, 30.0}},
                       {2, {120.0, 0.0, 30.0}},
                       {3, {-15.0, 75.0, 30.0}},
                       {4, {90.0, 150.0, 60.0}}};
  t.tip_in_tool = Eigen::Vector3d::Zero();
  t.role = ToolDefinition::kReferenceRole;
  return t;
}

Result<RigidTransform> FitRigidTransform(const std::vector<Eigen::Vector3d>& from,
                                         const std::vector<Eigen::Vector3d>& to) {
  if (from.size() != to.size()) return Fail("rigid fit: point counts differ");
  if (from.size() < 3)
    return Fail("rigid fit needs at least 3 points, got " + std::to_string(from.size()));
  const auto n = static_cast<Eigen::Index>(from.size());
  Eigen::Matrix3Xd src(3, n), dst(3, n);
  for (Eigen::Index i = 0; i < n; ++i) {
    src.col(i) = from[static_cast<size_t>(i)];
    dst.col(i) = to[static_cast<size_t>(i)];
  }
  // Collinear points leave the rotation about their line undetermined.
  const Eigen::Matrix3Xd centred = src.colwise() - src.rowwise().mean();
  const Eigen::Vector3d sv = Eigen::JacobiSVD<Eigen::Matrix3Xd>(centred).singularValues();
  if (sv(0) <= 0 || sv(1) / sv(0) < 1e-6) return Fail("rigid fit: points are collinear");
  if (!src.allFinite() || !dst.allFinite()) return Fail("rigid fit: non-finite point");
  const Eigen::Matrix4d T = Eigen::umeyama(src, dst, /*with_scaling=*/false);
  RigidTransform out;
  out.rotation = T.topLeftCorner<3, 3>();
  out.translation = T.topRightCorner<3, 1>();
  return out;
}

namespace {

struct Fit {
  RigidTransform transform;
  double rms = 0;
  std::map<int, double> residuals;
};

std::optional<Fit> FitIds(const ToolDefinition& tool, const std::map<int, Eigen::Vector3d>& seen,
                          const std::vector<int>& ids) {
  std::vector<Eigen::Vector3d> from, to;
  for (int id : ids) {
    from.push_back(tool.markers_in_tool.at(id));
    to.push_back(seen.at(id));
  }
  auto t = FitRigidTransform(from, to);
  if (!t.ok()) return std::nullopt;
  Fit fit{*t, 0, {}};
  double sum2 = 0;
  for (size_t i = 0; i < ids.size(); ++i) {
    const double e = (*t * from[i] - to[i]).norm();
    fit.residuals[ids[i]] = e;
    sum2 += e * e;
  }
  fit.rms = std::sqrt(sum2 / static_cast<double>(ids.size()));
  return fit;
}

}  // namespace

std::optional<ToolPose> FitTool(const ToolDefinition& tool,
                                const std::map<int, Eigen::Vector3d>& markers_in_world,
                                const ToolFitOptions& options) {
  std::vector<int> ids;
  for (const auto& [id, p] : markers_in_world) {
    if (tool.markers_in_tool.count(id)) ids.push_back(id);
  }
  if (ids.size() < 3) return std::nullopt;
  auto fit = FitIds(tool, markers_in_world, ids);
  if (!fit) return std::nullopt;

  // One bad marker (a reflection, a wrong blob) spreads its error over all
  // residuals, so the worst residual need not be the culprit: try leaving out
  // each marker and keep the subset that fits best.
  std::optional<int> rejected;
  double worst_residual = 0;
  for (const auto& [id, e] : fit->residuals) worst_residual = std::max(worst_residual, e);
  if (ids.size() >= 4 && worst_residual > options.outlier_threshold_mm) {
    std::optional<Fit> best;
    int best_left_out = 0;
    std::vector<int> best_ids;
    for (int left_out : ids) {
      std::vector<int> rest;
      for (int id : ids) {
        if (id != left_out) rest.push_back(id);
      }
      auto refit = FitIds(tool, markers_in_world, rest);
      if (refit && (!best || refit->rms < best->rms)) {
        best = refit;
        best_left_out = left_out;
        best_ids = rest;
      }
    }
    if (best) {
      const double left_out_error = (best->transform * tool.markers_in_tool.at(best_left_out) -
                                     markers_in_world.at(best_left_out))
                                        .norm();
      if (left_out_error > options.outlier_threshold_mm && best->rms < fit->rms) {
        fit = best;
        ids = best_ids;
        rejected = best_left_out;
      }
    }
  }
  if (fit->rms > options.max_rms_mm) return std::nullopt;

  ToolPose pose;
  pose.world_from_tool = fit->transform;
  pose.tip_in_world = fit->transform * tool.tip_in_tool;
  pose.rms_mm = fit->rms;
  pose.markers_used = ids;
  pose.rejected_marker = rejected;
  pose.residuals_mm = fit->residuals;
  return pose;
}

}  // namespace station::core
