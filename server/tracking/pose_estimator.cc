// Frame set -> tool pose.
#include "server/tracking/pose_estimator.h"

#include <Eigen/Cholesky>
#include <Eigen/Geometry>
#include <algorithm>
#include <cstddef>
#include <limits>
#include <map>
#include <set>

namespace station::server::tracking {
namespace {

// Gauss-Newton on the reprojection error of every marker view, from the
// Umeyama pose: the maximum-likelihood pose for Gaussian pixel noise, which
// the 3-D fit is not when triangulation errors are anisotropic (two cameras:
// depth errors dominate). Parameters: a rotation increment w on the left and a
// translation increment d, x = exp([w]) R p + t + d, so dx/dw = -[R p]x and
// dx/dd = I; each view adds its 2x3 projection Jacobian. Returns the pose
// unchanged when no step lowers the cost.
struct RefineView {
  const core::Matrix34d* P;
  Eigen::Vector3d point_in_tool;
  Eigen::Vector2d ideal_px;
};

double ReprojectionCost(const std::vector<RefineView>& views, const core::RigidTransform& T,
                        Eigen::Matrix<double, 6, 6>* JtJ, Eigen::Matrix<double, 6, 1>* Jtr) {
  double sum2 = 0;
  if (JtJ) JtJ->setZero();
  if (Jtr) Jtr->setZero();
  for (const auto& v : views) {
    const Eigen::Vector3d rp = T.rotation * v.point_in_tool;
    const Eigen::Vector3d h = *v.P * (rp + T.translation).homogeneous();
    if (!(h.z() > 0)) return std::numeric_limits<double>::infinity();
    const Eigen::Vector2d proj = h.head<2>() / h.z();
    const Eigen::Vector2d r = proj - v.ideal_px;
    sum2 += r.squaredNorm();
    if (!JtJ) continue;
    const Eigen::Matrix<double, 2, 3> dproj =
        (v.P->block<2, 3>(0, 0) - proj * v.P->block<1, 3>(2, 0)) / h.z();
    Eigen::Matrix3d skew;
    skew << 0, -rp.z(), rp.y(), rp.z(), 0, -rp.x(), -rp.y(), rp.x(), 0;
    Eigen::Matrix<double, 2, 6> J;
    J.leftCols<3>() = -dproj * skew;
    J.rightCols<3>() = dproj;
    *JtJ += J.transpose() * J;
    *Jtr += J.transpose() * r;
  }
  return sum2;
}

core::RigidTransform RefinePose(const std::vector<RefineView>& views, core::RigidTransform T) {
  constexpr int kIterations = 5;
  double current = ReprojectionCost(views, T, nullptr, nullptr);
  for (int iter = 0; iter < kIterations; ++iter) {
    Eigen::Matrix<double, 6, 6> JtJ;
    Eigen::Matrix<double, 6, 1> Jtr;
    ReprojectionCost(views, T, &JtJ, &Jtr);
    const Eigen::Matrix<double, 6, 1> step = JtJ.ldlt().solve(-Jtr);
    if (!step.allFinite()) break;
    const Eigen::Vector3d w = step.head<3>();
    const double angle = w.norm();
    const Eigen::Matrix3d dr = angle > 0 ? Eigen::AngleAxisd(angle, w / angle).toRotationMatrix()
                                         : Eigen::Matrix3d::Identity();
    const core::RigidTransform next{dr * T.rotation, T.translation + step.tail<3>()};
    const double next_cost = ReprojectionCost(views, next, nullptr, nullptr);
    if (!(next_cost < current)) break;
    T = next;
    current = next_cost;
    if (step.norm() < 1e-9) break;
  }
  return T;
}

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

}  // namespace

core::Status PoseEstimatorOptions::Validate() const {
  if (!(outlier_factor >= 1.0)) return core::Fail("outlier factor must be >= 1");
  if (!(outlier_min_px > 0)) return core::Fail("outlier threshold must be > 0 px");
  if (!(max_marker_rms_px > 0)) return core::Fail("max marker RMS must be > 0 px");
  if (!(fit.max_rms_mm > 0)) return core::Fail("max fit RMS must be > 0 mm");
  if (!(fit.outlier_threshold_mm > 0)) return core::Fail("marker outlier threshold must be > 0 mm");
  if (filter_reset_us < 0) return core::Fail("filter reset time must be >= 0 us");
  STATION_RETURN_IF_ERROR(tip_filter.Validate());
  STATION_RETURN_IF_ERROR(rotation_filter.Validate());
  return core::OkStatus();
}

PoseEstimator::PoseEstimator(std::vector<core::Camera> cameras, core::ToolDefinition tool,
                             PoseEstimatorOptions options)
    : cameras_(std::move(cameras)),
      tool_(std::move(tool)),
      options_(options),
      tip_filter_(options.tip_filter),
      rotation_filter_(options.rotation_filter) {}

PoseEstimator::Tracks PoseEstimator::CollectViews(const FrameSet& set) const {
  Tracks tracks;
  for (const auto& f : set.frames) {
    STATION_CHECK(f.camera_index < cameras_.size(), "pose estimator: camera index out of range");
    const core::Camera& camera = cameras_[f.camera_index];
    for (const auto& m : f.frame.markers) {
      if (!tool_.markers_in_tool.count(m.id)) continue;
      auto ideal = camera.Undistort(Eigen::Vector2d(m.u, m.v));
      if (!ideal.ok()) continue;  // a centroid the lens model cannot invert
      tracks[m.id].views.push_back({f.camera_index, *ideal});
    }
  }
  return tracks;
}

std::optional<core::Triangulated> PoseEstimator::TriangulateViews(
    const std::vector<View>& views) const {
  std::vector<core::ViewObservation> obs;
  obs.reserve(views.size());
  for (const auto& v : views)
    obs.push_back({cameras_[v.camera_index].ideal_projection(), v.ideal_px});
  return core::Triangulate(obs, options_.triangulation);
}

void PoseEstimator::TriangulateTrack(MarkerTrack& track, int* rejected_views) const {
  std::vector<View> kept = track.views;
  auto point = TriangulateViews(kept);
  // Outlier views: only when some residual is suspicious (the common case costs
  // one triangulation). The test uses the point triangulated without the
  // suspect, since a bad view drags the joint solution and inflates the
  // residuals of the good ones (a median of those would hide it).
  while (point && kept.size() >= 3 &&
         *std::max_element(point->residuals_px.begin(), point->residuals_px.end()) >
             options_.outlier_min_px) {
    std::optional<core::Triangulated> best_rest;
    size_t best_i = 0;
    for (size_t i = 0; i < kept.size(); ++i) {
      std::vector<View> others = kept;
      others.erase(others.begin() + static_cast<std::ptrdiff_t>(i));
      auto rest = TriangulateViews(others);
      if (rest && (!best_rest || rest->rms_px < best_rest->rms_px)) {
        best_rest = rest;
        best_i = i;
      }
    }
    if (!best_rest) break;
    const View& suspect = kept[best_i];
    const auto suspect_px = core::ProjectWithMatrix(
        cameras_[suspect.camera_index].ideal_projection(), best_rest->point_in_world);
    const double suspect_error = suspect_px ? (*suspect_px - suspect.ideal_px).norm()
                                            : std::numeric_limits<double>::infinity();
    const double threshold = std::max(options_.outlier_factor * Median(best_rest->residuals_px),
                                      options_.outlier_min_px);
    if (suspect_error <= threshold) break;
    kept.erase(kept.begin() + static_cast<std::ptrdiff_t>(best_i));
    point = best_rest;
    if (rejected_views) ++*rejected_views;
  }
  if (!point || point->rms_px > options_.max_marker_rms_px) return;
  track.point = std::move(point);
  track.kept = std::move(kept);
}

core::RigidTransform PoseEstimator::Refine(const Tracks& tracks, const std::vector<int>& markers,
                                           const core::RigidTransform& world_from_tool) const {
  // The views kept by triangulation (outlier views stay out) of the markers
  // the fit kept.
  std::vector<RefineView> views;
  for (int id : markers) {
    for (const View& v : tracks.at(id).kept) {
      views.push_back(
          {&cameras_[v.camera_index].ideal_projection(), tool_.markers_in_tool.at(id), v.ideal_px});
    }
  }
  return RefinePose(views, world_from_tool);
}

void PoseEstimator::Filter(int64_t t_us, Eigen::Vector3d& tip, Eigen::Quaterniond& rotation) {
  if (last_visible_t_us_ && t_us - *last_visible_t_us_ > options_.filter_reset_us) {
    tip_filter_.Reset();
    rotation_filter_.Reset();
  }
  const double t_s = static_cast<double>(t_us) * 1e-6;
  tip = tip_filter_.Filter(tip, t_s);
  rotation = rotation_filter_.Filter(rotation, t_s);
}

core::PoseMessage PoseEstimator::Estimate(const FrameSet& set, EstimateDetails* details) {
  EstimateDetails local;
  EstimateDetails& d = details ? *details : local;
  d = EstimateDetails{};
  core::PoseMessage pose;
  pose.t_us = set.t_us;
  pose.tool = tool_.name;

  Tracks tracks = CollectViews(set);
  std::map<int, Eigen::Vector3d> markers_in_world;  // the fit's input
  for (auto& [id, track] : tracks) {
    if (track.views.size() < 2) continue;
    TriangulateTrack(track, &d.views_rejected);
    if (track.point) markers_in_world[id] = track.point->point_in_world;
  }
  d.markers_triangulated = static_cast<int>(markers_in_world.size());

  auto fit = core::FitTool(tool_, markers_in_world, options_.fit);
  if (!fit) return pose;  // visible = false

  d.rejected_marker = fit->rejected_marker;
  d.raw_rms_mm = fit->rms_mm;
  pose.visible = true;
  pose.rms_mm = fit->rms_mm;
  std::set<size_t> used_cameras;
  for (int id : fit->markers_used) {
    const MarkerTrack& track = tracks.at(id);
    pose.marker_ids.push_back(id);
    pose.markers.push_back(track.point->point_in_world);
    for (const View& v : track.kept) used_cameras.insert(v.camera_index);
  }
  for (size_t c : used_cameras) pose.cameras.push_back(cameras_[c].name());

  const core::RigidTransform world_from_tool =
      Refine(tracks, fit->markers_used, fit->world_from_tool);
  Eigen::Vector3d tip = world_from_tool * tool_.tip_in_tool;
  Eigen::Quaterniond rotation = world_from_tool.Quaternion();
  d.raw_tip = tip;
  if (options_.filter) Filter(set.t_us, tip, rotation);
  last_visible_t_us_ = set.t_us;
  pose.tip = tip;
  pose.rotation = rotation;
  return pose;
}

}  // namespace station::server::tracking
