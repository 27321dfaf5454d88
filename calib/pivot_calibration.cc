// Pivot calibration: tool poses from a recording, then the fixed-point least
// squares with iterative outlier rejection.
#include "calib/pivot_calibration.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <map>
#include <optional>
#include <set>

#include "calib/capture_pairing.h"
#include "core/reprojection_pose.h"
#include "core/triangulation.h"

namespace station::calib {
namespace {

using core::Fail;
using core::Result;

double Median(std::vector<double> v) {
  const size_t mid = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(mid), v.end());
  return v[mid];
}

std::string Deg(double deg) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.1f", deg);
  return buf;
}

// Tip and pivot from the normal equations of R_i (x - c_i) + g_i = p with
// g_i = t_i + R_i c_i (the fitted markers' centre, whose noise is
// independent of the rotation's), p eliminated:
//   (n I - S'S / n) x = sum c_i - sum R_i' g_i + S' (G - sum R_k c_k) / n,
// S = sum R_i, G = sum g_i. Products of one pose with itself are exact
// (R_i' R_i = I); the others use the bias-corrected rotations (SolvePivot).
struct PivotSolution {
  Eigen::Vector3d tip, pivot;
};

PivotSolution SolveCorrected(const std::vector<PivotPose>& poses, const std::vector<size_t>& used) {
  const auto n = static_cast<double>(used.size());
  Eigen::Matrix3d S = Eigen::Matrix3d::Zero(), self = Eigen::Matrix3d::Zero();
  Eigen::Vector3d G = Eigen::Vector3d::Zero(), sum_c = Eigen::Vector3d::Zero(),
                  sum_rc = Eigen::Vector3d::Zero(), sum_rg = Eigen::Vector3d::Zero(),
                  self_c = Eigen::Vector3d::Zero();
  for (size_t i : used) {
    const PivotPose& q = poses[i];
    const Eigen::Matrix3d& R = q.world_from_tool.rotation;
    const Eigen::Matrix3d D = q.rotation_cov.trace() * Eigen::Matrix3d::Identity() - q.rotation_cov;
    const Eigen::Matrix3d Rc = R * (Eigen::Matrix3d::Identity() + 0.5 * D);
    const Eigen::Vector3d g = q.world_from_tool.translation + R * q.centroid_in_tool;
    S += Rc;
    self += Rc.transpose() * Rc;
    G += g;
    sum_c += q.centroid_in_tool;
    sum_rc += Rc * q.centroid_in_tool;
    self_c += Rc.transpose() * Rc * q.centroid_in_tool;
    sum_rg += Rc.transpose() * g;
  }
  // S'S and S' sum R_k c_k with their i = k terms made exact.
  const Eigen::Matrix3d StS = S.transpose() * S - self + n * Eigen::Matrix3d::Identity();
  const Eigen::Vector3d StRc = S.transpose() * sum_rc - self_c + sum_c;
  const Eigen::Matrix3d M = n * Eigen::Matrix3d::Identity() - StS / n;
  const Eigen::Vector3d rhs = sum_c - sum_rg + (S.transpose() * G - StRc) / n;
  PivotSolution out;
  out.tip = M.ldlt().solve(rhs);
  out.pivot = (S * out.tip - sum_rc + G) / n;
  return out;
}

}  // namespace

void SetPoseUncertainty(const core::ToolDefinition& tool, const std::vector<int>& markers_used,
                        double rms_mm, PivotPose& pose) {
  pose.centroid_in_tool.setZero();
  pose.rotation_cov.setZero();
  std::vector<Eigen::Vector3d> m;
  for (int id : markers_used) {
    if (auto it = tool.markers_in_tool.find(id); it != tool.markers_in_tool.end())
      m.push_back(it->second);
  }
  if (m.size() < 3) return;
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (const auto& p : m) c += p;
  c /= static_cast<double>(m.size());
  Eigen::Matrix3d info = Eigen::Matrix3d::Zero();
  for (const auto& p : m) {
    const Eigen::Vector3d d = p - c;
    info += d.squaredNorm() * Eigen::Matrix3d::Identity() - d * d.transpose();
  }
  const auto N = static_cast<double>(m.size());
  const double variance = N * rms_mm * rms_mm / (3 * N - 6);
  // Collinear markers leave the rotation about their line undetermined.
  const Eigen::FullPivLU<Eigen::Matrix3d> lu(info);
  if (!lu.isInvertible()) return;
  pose.centroid_in_tool = c;
  pose.rotation_cov = variance * lu.inverse();
}

core::Status PivotOptions::Validate() const {
  if (min_poses < 10) return Fail("pivot calibration needs at least 10 poses (min_poses)");
  if (!(min_rotation_deg > 0.0)) return Fail("min_rotation_deg must be > 0");
  if (!(outlier_factor > 1.0)) return Fail("outlier_factor must be > 1");
  if (!(outlier_floor_mm >= 0.0)) return Fail("outlier_floor_mm must be >= 0");
  if (max_outlier_rounds < 0) return Fail("max_outlier_rounds must be >= 0");
  if (pair_tolerance_us < 0) return Fail("pair_tolerance_us must be >= 0");
  return core::OkStatus();
}

double RotationSpreadDeg(const std::vector<const core::RigidTransform*>& poses) {
  // The angle of R_a^T R_b is acos((trace - 1) / 2); the smallest trace is the
  // largest angle, so only one acos is needed.
  double min_trace = 3.0;
  for (size_t a = 0; a < poses.size(); ++a) {
    for (size_t b = a + 1; b < poses.size(); ++b) {
      const double trace = (poses[a]->rotation.transpose() * poses[b]->rotation).trace();
      min_trace = std::min(min_trace, trace);
    }
  }
  const double c = std::clamp((min_trace - 1.0) / 2.0, -1.0, 1.0);
  return std::acos(c) * 180.0 / M_PI;
}

namespace {

using FramesByCamera = std::map<std::string, std::vector<const core::FrameMessage*>>;

// The recording's frames by camera, each camera's in capture order; every
// camera must be in the calibration and at least 2 must be there.
Result<FramesByCamera> GroupByCamera(const std::vector<core::FrameMessage>& frames,
                                     const core::Calibration& calibration) {
  FramesByCamera by_camera;
  for (const auto& f : frames) {
    if (!calibration.Find(f.camera)) {
      return Fail("the recording has frames of camera '" + f.camera +
                  "', which is not in the calibration");
    }
    by_camera[f.camera].push_back(&f);
  }
  if (by_camera.size() < 2) {
    return Fail("the recording has frames of " + std::to_string(by_camera.size()) +
                " camera(s); triangulation needs at least 2");
  }
  for (auto& [name, v] : by_camera) {
    std::sort(v.begin(), v.end(), [](const core::FrameMessage* x, const core::FrameMessage* y) {
      return x->t_us < y->t_us;
    });
  }
  return by_camera;
}

int64_t TimeOf(const core::FrameMessage* f) { return f->t_us; }

// The tool's marker views of one capture instant (ideal pixels) by marker id.
using InstantViews = std::map<int, std::vector<core::ViewObservation>>;

InstantViews ViewsOfInstant(const std::vector<const core::FrameMessage*>& instant,
                            const core::Calibration& calibration,
                            const core::ToolDefinition& tool) {
  InstantViews views;
  for (const core::FrameMessage* f : instant) {
    const core::Camera* cam = calibration.Find(f->camera);
    for (const auto& m : f->markers) {
      if (!tool.markers_in_tool.count(m.id)) continue;
      auto ideal = cam->Undistort(Eigen::Vector2d(m.u, m.v));
      if (!ideal.ok()) continue;  // far outside the lens model: not a usable centroid
      views[m.id].push_back({cam->ideal_projection(), *ideal});
    }
  }
  return views;
}

// The markers seen by >= 2 cameras, triangulated (world mm, by marker id).
std::map<int, Eigen::Vector3d> TriangulateInstant(const InstantViews& views) {
  std::map<int, Eigen::Vector3d> markers;
  for (const auto& [id, v] : views) {
    if (v.size() < 2) continue;
    if (auto p = core::Triangulate(v)) markers[id] = p->point_in_world;
  }
  return markers;
}

// The fitted pose refined to the maximum-likelihood pose on the views of
// the markers the fit used, with the rotation covariance (tool frame) from
// its information and the pixel noise its residuals show. The markers'
// centre stays the point whose position SolvePivot treats as independent
// of the rotation. false: no refinement (the fit's pose is kept).
bool RefineOnReprojection(const InstantViews& views, const core::ToolDefinition& tool,
                          const core::ToolPose& fit, PivotPose& pose) {
  std::vector<core::PoseView> pose_views;
  for (int id : fit.markers_used) {
    for (const auto& v : views.at(id))
      pose_views.push_back({v.P, tool.markers_in_tool.at(id), v.pixel});
  }
  if (pose_views.size() < 7) return false;  // 6 dof: no residual left for the noise
  auto refined = core::RefinePoseOnReprojection(pose_views, fit.world_from_tool);
  if (!refined.ok()) return false;
  pose.world_from_tool = refined->world_from_model;
  const double n = static_cast<double>(pose_views.size());
  const double sigma2 = refined->final_rms_px * refined->final_rms_px * n / (2 * n - 6);
  const Eigen::Matrix3d& R = pose.world_from_tool.rotation;
  pose.rotation_cov =
      R.transpose() * core::PoseCovariance(*refined, std::sqrt(sigma2)).topLeftCorner<3, 3>() * R;
  return true;
}

}  // namespace

Result<std::vector<PivotPose>> ToolPosesFromRecording(const std::vector<core::FrameMessage>& frames,
                                                      const core::Calibration& calibration,
                                                      const core::ToolDefinition& tool,
                                                      const PivotOptions& options) {
  STATION_RETURN_IF_ERROR(options.Validate());
  auto grouped = GroupByCamera(frames, calibration);
  if (!grouped.ok()) return grouped.error();
  const FramesByCamera& by_camera = *grouped;
  // The camera with the most frames is the reference the others pair with.
  std::string ref;
  for (const auto& [name, v] : by_camera) {
    if (ref.empty() || v.size() > by_camera.at(ref).size()) ref = name;
  }
  int64_t tolerance = options.pair_tolerance_us;
  if (tolerance == 0) {
    std::vector<int64_t> t;
    for (const core::FrameMessage* f : by_camera.at(ref)) t.push_back(f->t_us);
    tolerance = HalfMedianPeriodUs(t);
  }

  std::vector<PivotPose> poses;
  int unfitted = 0;
  for (const core::FrameMessage* rf : by_camera.at(ref)) {
    // The frame of each camera nearest to the reference instant.
    std::vector<const core::FrameMessage*> instant{rf};
    for (const auto& [name, v] : by_camera) {
      if (name == ref) continue;
      if (auto* best = NearestInTime(v, rf->t_us, tolerance, TimeOf)) instant.push_back(*best);
    }
    if (instant.size() < 2) continue;
    const InstantViews views = ViewsOfInstant(instant, calibration, tool);
    auto fit = core::FitTool(tool, TriangulateInstant(views), options.fit);
    if (!fit) {
      ++unfitted;
      continue;
    }
    PivotPose pose;
    pose.t_us = rf->t_us;
    pose.world_from_tool = fit->world_from_tool;
    pose.fit_rms_mm = fit->rms_mm;
    SetPoseUncertainty(tool, fit->markers_used, fit->rms_mm, pose);
    if (options.refine_on_reprojection) RefineOnReprojection(views, tool, *fit, pose);
    poses.push_back(pose);
  }
  if (options.progress) {
    options.progress(std::to_string(poses.size()) + " tool poses fitted (" +
                     std::to_string(unfitted) + " instants without a fit, reference camera " + ref +
                     ")");
  }
  if (poses.empty()) {
    return Fail("no instant of the recording shows tool '" + tool.name +
                "' with >= 3 of its markers in >= 2 cameras");
  }
  return poses;
}

Result<PivotResult> SolvePivot(std::vector<PivotPose> poses, const PivotOptions& options) {
  STATION_RETURN_IF_ERROR(options.Validate());
  PivotResult result;
  std::vector<size_t> used(poses.size());
  for (size_t i = 0; i < used.size(); ++i) used[i] = i;
  for (int round = 0;; ++round) {
    if (static_cast<int>(used.size()) < options.min_poses) {
      return Fail("pivot calibration needs at least " + std::to_string(options.min_poses) +
                  " poses, got " + std::to_string(used.size()) +
                  (used.size() < poses.size() ? " after outlier rejection" : ""));
    }
    std::vector<const core::RigidTransform*> rotations;
    for (size_t i : used) rotations.push_back(&poses[i].world_from_tool);
    result.rotation_spread_deg = RotationSpreadDeg(rotations);
    if (result.rotation_spread_deg < options.min_rotation_deg) {
      return Fail("the tool rotates by only " + Deg(result.rotation_spread_deg) +
                  " deg; pivot it by at least " + Deg(options.min_rotation_deg) +
                  " deg about its tip");
    }
    // R_i t_tip + t_i = p_pivot for every pose i: A's rank (the solve is
    // SolveCorrected's).
    const auto n = static_cast<Eigen::Index>(used.size());
    Eigen::MatrixXd A(3 * n, 6);
    for (Eigen::Index k = 0; k < n; ++k) {
      const core::RigidTransform& T = poses[used[static_cast<size_t>(k)]].world_from_tool;
      A.block<3, 3>(3 * k, 0) = T.rotation;
      A.block<3, 3>(3 * k, 3) = -Eigen::Matrix3d::Identity();
    }
    const Eigen::JacobiSVD<Eigen::MatrixXd> svd(A);
    const Eigen::VectorXd s = svd.singularValues();
    // Rotations about a single axis leave the tip's position along that axis
    // undetermined: A loses rank however large the angle.
    if (s(5) < 1e-3 * s(0)) {
      return Fail(
          "the poses rotate about a single axis only; tilt the tool in two directions "
          "about its tip");
    }
    const PivotSolution x = SolveCorrected(poses, used);
    result.tip_in_tool = x.tip;
    result.pivot_in_world = x.pivot;
    for (auto& p : poses) {
      p.residual_mm = (p.world_from_tool * result.tip_in_tool - result.pivot_in_world).norm();
    }
    std::vector<double> residuals;
    for (size_t i : used) residuals.push_back(poses[i].residual_mm);
    const double limit =
        std::max(options.outlier_floor_mm, options.outlier_factor * Median(residuals));
    // Every pose is judged against the current fit, so that a good pose
    // dropped while the outliers still pulled the first fit comes back.
    std::vector<size_t> kept;
    for (size_t i = 0; i < poses.size(); ++i) {
      if (poses[i].residual_mm <= limit) kept.push_back(i);
    }
    if (kept == used || round >= options.max_outlier_rounds) break;
    used = std::move(kept);
  }
  const std::set<size_t> used_set(used.begin(), used.end());
  double sum_sq = 0.0;
  for (size_t i = 0; i < poses.size(); ++i) {
    poses[i].rejected = !used_set.count(i);
    if (poses[i].rejected) continue;
    sum_sq += poses[i].residual_mm * poses[i].residual_mm;
    result.max_residual_mm = std::max(result.max_residual_mm, poses[i].residual_mm);
  }
  result.poses_used = static_cast<int>(used.size());
  result.poses_rejected = static_cast<int>(poses.size() - used.size());
  result.rmse_mm = std::sqrt(sum_sq / static_cast<double>(used.size()));
  result.poses = std::move(poses);
  return result;
}

}  // namespace station::calib
