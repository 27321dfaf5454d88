// The 2-camera re-solve: monocular tool poses from the reference camera,
// then one joint adjustment of the camera and the tool poses.
#include "server/tracking/camera_resolve_pair.h"

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>

#include "calib/bundle_model.h"
#include "core/dlt.h"

namespace station::server::tracking {
namespace {

constexpr double kRadToDeg = 180.0 / M_PI;
constexpr int kMaxIterations = 100;

// Residual (px) of one tool marker seen by one camera: the marker placed
// by the tool pose (angle-axis, translation: world_from_tool), then
// calib::ReprojectionResidual.
struct ToolMarkerResidual {
  ToolMarkerResidual(const Eigen::Vector2d& observed_px, const Eigen::Vector3d& marker_in_tool)
      : reprojection(observed_px), marker(marker_in_tool) {}

  template <typename T>
  bool operator()(const T* intrinsics, const T* camera_pose, const T* tool_pose,
                  T* residual) const {
    const T m[3] = {T(marker.x()), T(marker.y()), T(marker.z())};
    T world[3];
    ceres::AngleAxisRotatePoint(tool_pose, m, world);
    for (int i = 0; i < 3; ++i) world[i] += tool_pose[3 + i];
    return reprojection(intrinsics, camera_pose, world, residual);
  }

  calib::ReprojectionResidual reprojection;
  Eigen::Vector3d marker;
};

// One camera's observations of the instants, as residuals on its blocks.
void AddCamera(ceres::Problem& problem,
               const std::vector<const std::map<int, Eigen::Vector2d>*>& px,
               const core::ToolDefinition& tool, double huber_px, calib::IntrinsicsBlock& intr,
               calib::PoseBlock& pose, std::vector<calib::PoseBlock>& tools) {
  for (size_t i = 0; i < px.size(); ++i) {
    for (const auto& [id, uv] : *px[i]) {
      auto it = tool.markers_in_tool.find(id);
      if (it == tool.markers_in_tool.end()) continue;
      auto* cost = new ceres::AutoDiffCostFunction<ToolMarkerResidual, 2, 10, 6, 6>(
          new ToolMarkerResidual(uv, it->second));
      problem.AddResidualBlock(cost, new ceres::HuberLoss(huber_px), intr.data(), pose.data(),
                               tools[i].data());
    }
  }
  problem.SetParameterBlockConstant(intr.data());
}

double Rms(const core::Camera& camera, const std::vector<ToolSighting>& sightings,
           const core::ToolDefinition& tool) {
  double sum2 = 0;
  int n = 0;
  for (const auto& s : sightings) {
    for (const auto& [id, px] : s.raw_px) {
      auto projected = camera.Project(s.world_from_tool * tool.markers_in_tool.at(id));
      if (!projected) return std::numeric_limits<double>::infinity();
      sum2 += (*projected - px).squaredNorm();
      ++n;
    }
  }
  return n ? std::sqrt(sum2 / n) : 0.0;
}

}  // namespace

core::Result<std::vector<core::RigidTransform>> PoseToolMonocular(
    const core::Camera& camera, const core::ToolDefinition& tool,
    const std::map<int, Eigen::Vector2d>& raw_px) {
  std::vector<cv::Point3d> object;
  std::vector<cv::Point2d> image;
  std::vector<Eigen::Vector3d> points;
  for (const auto& [id, px] : raw_px) {
    auto it = tool.markers_in_tool.find(id);
    if (it == tool.markers_in_tool.end()) continue;
    object.emplace_back(it->second.x(), it->second.y(), it->second.z());
    image.emplace_back(px.x(), px.y());
    points.push_back(it->second);
  }
  if (object.size() < 4)
    return core::Fail("a monocular tool pose needs >= 4 markers, got " +
                      std::to_string(object.size()));
  cv::Mat K;
  cv::eigen2cv(camera.intrinsics().K, K);
  const core::Distortion& d = camera.intrinsics().distortion;
  const cv::Mat dist = (cv::Mat_<double>(1, 5) << d.k1, d.k2, d.p1, d.p2, d.k3);
  // A planar marker set has two poses that fit one view about as well
  // (IPPE returns both); otherwise SQPnP's one.
  const int method = core::CheckNonCoplanar(points).ok() ? cv::SOLVEPNP_SQPNP : cv::SOLVEPNP_IPPE;
  std::vector<cv::Mat> rvecs, tvecs;
  try {
    cv::solvePnPGeneric(object, image, K, dist, rvecs, tvecs, false,
                        static_cast<cv::SolvePnPMethod>(method));
  } catch (const cv::Exception& e) {
    return core::Fail(std::string("solvePnP failed: ") + e.what());
  }
  std::vector<core::RigidTransform> out;
  for (size_t i = 0; i < rvecs.size(); ++i) {
    // IPPE's closed form leaves pixels of error at 0.5 px noise: refined
    // on the reprojection error, each stays in its own basin.
    cv::solvePnPRefineLM(object, image, K, dist, rvecs[i], tvecs[i]);
    const calib::PoseBlock block{rvecs[i].at<double>(0), rvecs[i].at<double>(1),
                                 rvecs[i].at<double>(2), tvecs[i].at<double>(0),
                                 tvecs[i].at<double>(1), tvecs[i].at<double>(2)};
    const core::RigidTransform camera_from_tool = calib::FromBlock(block);
    if (camera_from_tool.translation.z() > 0)
      out.push_back(camera.camera_from_world().Inverse() * camera_from_tool);
  }
  if (out.empty()) return core::Fail("solvePnP found no tool pose in front of the camera");
  return out;
}

core::Result<CameraResolveResult> ResolveCameraPoseFromPair(
    const core::Camera& camera, const core::Camera& reference, const core::ToolDefinition& tool,
    const std::vector<PairSighting>& sightings, const CameraResolveOptions& options) {
  STATION_RETURN_IF_ERROR(options.Validate());
  if (!reference.has_model())
    return core::Fail("reference camera '" + reference.name() + "' has no lens model (a DLT)");
  std::vector<ToolSighting> posed;
  std::vector<std::vector<core::RigidTransform>> candidates;
  std::vector<const std::map<int, Eigen::Vector2d>*> reference_px;
  for (const auto& s : sightings) {
    if (s.resolve_px.empty()) continue;
    auto poses = PoseToolMonocular(reference, tool, s.reference_px);
    if (!poses.ok()) continue;
    // A pose that does not even fit its own view (a marker mislabelled,
    // the plane seen edge-on) would only pull the solve.
    std::erase_if(*poses, [&](const core::RigidTransform& c) {
      return Rms(reference, {{c, s.reference_px}}, tool) > options.pose.huber_px;
    });
    if (poses->empty()) continue;
    posed.push_back({poses->front(), s.resolve_px});
    candidates.push_back(std::move(*poses));
    reference_px.push_back(&s.reference_px);
  }
  // Of a planar tool's two candidates, the one the camera's old pose sees
  // best (a bump moves it by a degree or two, the wrong candidate is off
  // by tens). Then the camera from those poses, which also checks the
  // evidence (counts, points in one plane).
  for (size_t i = 0; i < posed.size(); ++i) {
    double best = std::numeric_limits<double>::infinity();
    for (const auto& c : candidates[i]) {
      const double rms = Rms(camera, {{c, posed[i].raw_px}}, tool);
      if (rms < best) {
        best = rms;
        posed[i].world_from_tool = c;
      }
    }
  }
  auto start = ResolveCameraPose(camera, tool, posed, options);
  if (!start.ok()) {
    return core::Fail(start.error().message + " (" + std::to_string(posed.size()) + " of " +
                      std::to_string(sightings.size()) + " instants posed by '" + reference.name() +
                      "' alone, which needs >= 4 markers)");
  }
  calib::IntrinsicsBlock intr = calib::ToBlock(camera.intrinsics());
  calib::IntrinsicsBlock ref_intr = calib::ToBlock(reference.intrinsics());
  calib::PoseBlock pose = calib::ToBlock(start->camera.camera_from_world());
  calib::PoseBlock ref_pose = calib::ToBlock(reference.camera_from_world());
  std::vector<calib::PoseBlock> tools;
  std::vector<const std::map<int, Eigen::Vector2d>*> resolve_px;
  for (const auto& s : posed) {
    tools.push_back(calib::ToBlock(s.world_from_tool));
    resolve_px.push_back(&s.raw_px);
  }
  ceres::Problem problem;
  AddCamera(problem, reference_px, tool, options.pose.huber_px, ref_intr, ref_pose, tools);
  problem.SetParameterBlockConstant(ref_pose.data());  // the world's reference
  AddCamera(problem, resolve_px, tool, options.pose.huber_px, intr, pose, tools);
  ceres::Solver::Summary summary;
  ceres::Solve(calib::CalibrationSolverOptions(ceres::SPARSE_SCHUR, kMaxIterations, 1e-12),
               &problem, &summary);
  if (!summary.IsSolutionUsable())
    return core::Fail("camera '" + camera.name() +
                      "': joint refinement failed: " + summary.message);
  for (size_t i = 0; i < posed.size(); ++i) posed[i].world_from_tool = calib::FromBlock(tools[i]);
  CameraResolveResult result = *start;
  result.camera =
      core::Camera::FromModel(camera.name(), camera.intrinsics(), calib::FromBlock(pose));
  result.rms_after_px = Rms(result.camera, posed, tool);
  result.camera.set_rms_px(std::max(camera.rms_px(), result.rms_after_px));
  const Eigen::Matrix3d change =
      result.camera.camera_from_world().rotation * camera.camera_from_world().rotation.transpose();
  result.rotation_change_deg = Eigen::AngleAxisd(change).angle() * kRadToDeg;
  result.centre_change_mm = (result.camera.CentreInWorld() - camera.CentreInWorld()).norm();
  return result;
}

}  // namespace station::server::tracking
