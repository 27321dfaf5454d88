// The one-camera re-solve from live tool sightings.
#include "server/tracking/camera_resolve.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

#include "server/tracking/camera_resolve_pair.h"

namespace station::server::tracking {
namespace {

constexpr double kRadToDeg = 180.0 / M_PI;

// RMS (px) of the camera's reprojection of the points; +inf behind it.
double ReprojectionRms(const core::Camera& camera, const std::vector<Eigen::Vector3d>& points,
                       const std::vector<Eigen::Vector2d>& pixels) {
  double sum2 = 0;
  for (size_t i = 0; i < points.size(); ++i) {
    auto px = camera.Project(points[i]);
    if (!px) return std::numeric_limits<double>::infinity();
    sum2 += (*px - pixels[i]).squaredNorm();
  }
  return points.empty() ? 0.0 : std::sqrt(sum2 / static_cast<double>(points.size()));
}

}  // namespace

core::Status CameraResolveOptions::Validate() const {
  if (min_sightings < 1) return core::Fail("re-solve needs min sightings >= 1");
  if (min_points < 6) return core::Fail("re-solve needs min points >= 6");
  return pose.Validate();
}

namespace {

// The markers of `frame` that are the tool's and seen exactly once.
std::map<int, Eigen::Vector2d> SingleMarkers(const core::FrameMessage& frame,
                                             const core::ToolDefinition& tool) {
  std::map<int, int> count;
  for (const auto& m : frame.markers) ++count[m.id];
  std::map<int, Eigen::Vector2d> out;
  for (const auto& m : frame.markers) {
    if (count[m.id] == 1 && tool.markers_in_tool.count(m.id)) out[m.id] = Eigen::Vector2d(m.u, m.v);
  }
  return out;
}

}  // namespace

core::Result<CameraResolveResult> ResolveCameraPose(const core::Camera& camera,
                                                    const core::ToolDefinition& tool,
                                                    const std::vector<ToolSighting>& sightings,
                                                    const CameraResolveOptions& options) {
  if (!camera.has_model())
    return core::Fail("camera '" + camera.name() + "': re-solve needs a lens model, not a DLT");
  if (static_cast<int>(sightings.size()) < options.min_sightings) {
    return core::Fail("camera '" + camera.name() + "': " + std::to_string(sightings.size()) +
                      " tool sightings, at least " + std::to_string(options.min_sightings) +
                      " are needed");
  }
  std::vector<Eigen::Vector3d> points;
  std::vector<Eigen::Vector2d> pixels;
  for (const auto& s : sightings) {
    for (const auto& [id, px] : s.raw_px) {
      auto it = tool.markers_in_tool.find(id);
      if (it == tool.markers_in_tool.end()) continue;
      points.push_back(s.world_from_tool * it->second);
      pixels.push_back(px);
    }
  }
  if (static_cast<int>(points.size()) < options.min_points) {
    return core::Fail("camera '" + camera.name() + "': " + std::to_string(points.size()) +
                      " marker views, at least " + std::to_string(options.min_points) +
                      " are needed");
  }
  auto pose = calib::EstimateCameraPose(camera.intrinsics(), points, pixels, options.pose, nullptr);
  if (!pose.ok()) return core::Fail("camera '" + camera.name() + "': " + pose.error().message);
  CameraResolveResult result;
  result.points = static_cast<int>(points.size());
  result.rms_before_px = ReprojectionRms(camera, points, pixels);
  result.camera = core::Camera::FromModel(camera.name(), camera.intrinsics(), *pose);
  result.rms_after_px = ReprojectionRms(result.camera, points, pixels);
  result.camera.set_rms_px(std::max(camera.rms_px(), result.rms_after_px));
  const Eigen::Matrix3d change = pose->rotation * camera.camera_from_world().rotation.transpose();
  result.rotation_change_deg = Eigen::AngleAxisd(change).angle() * kRadToDeg;
  result.centre_change_mm = (result.camera.CentreInWorld() - camera.CentreInWorld()).norm();
  return result;
}

CameraResolveCollector::CameraResolveCollector(const std::vector<core::Camera>& cameras,
                                               core::ToolDefinition tool, size_t camera_index,
                                               PoseEstimatorOptions options, size_t max_sightings)
    : camera_(cameras.at(camera_index)),
      cameras_(cameras),
      tool_(tool),
      camera_index_(camera_index),
      estimator_(cameras, std::move(tool),
                 [&] {
                   options.filter = false;  // raw poses: the filter lags a moving tool
                   return options;
                 }()),
      max_sightings_(std::max<size_t>(max_sightings, 1)) {}

bool CameraResolveCollector::AddPair(const FrameSet& set) {
  PairSighting sighting;
  for (const auto& f : set.frames) {
    (f.camera_index == camera_index_ ? sighting.resolve_px : sighting.reference_px) =
        SingleMarkers(f.frame, tool_);
  }
  // The reference poses the tool alone: all 4 of a probe's markers.
  if (sighting.resolve_px.empty() || sighting.reference_px.size() < 4) return false;
  pairs_.push_back(std::move(sighting));
  if (pairs_.size() > max_sightings_) pairs_.pop_front();
  return true;
}

bool CameraResolveCollector::Add(const FrameSet& set) {
  if (cameras_.size() == 2) return AddPair(set);
  FrameSet others = set;
  others.frames.clear();
  const core::FrameMessage* own = nullptr;
  for (const auto& f : set.frames) {
    if (f.camera_index == camera_index_)
      own = &f.frame;
    else
      others.frames.push_back(f);
  }
  if (!own) return false;
  EstimateDetails details;
  if (!estimator_.Estimate(others, &details).visible || !details.world_from_tool) return false;
  ToolSighting sighting;
  sighting.world_from_tool = *details.world_from_tool;
  sighting.raw_px = SingleMarkers(*own, tool_);
  if (sighting.raw_px.empty()) return false;
  sightings_.push_back(std::move(sighting));
  if (sightings_.size() > max_sightings_) sightings_.pop_front();
  return true;
}

core::Result<CameraResolveResult> CameraResolveCollector::Solve(
    const CameraResolveOptions& options) const {
  if (cameras_.size() == 2) {
    return ResolveCameraPoseFromPair(camera_, cameras_.at(1 - camera_index_), tool_,
                                     std::vector<PairSighting>(pairs_.begin(), pairs_.end()),
                                     options);
  }
  return ResolveCameraPose(
      camera_, tool_, std::vector<ToolSighting>(sightings_.begin(), sightings_.end()), options);
}

}  // namespace station::server::tracking
