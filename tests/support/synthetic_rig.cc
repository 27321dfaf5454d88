// Synthetic rig geometry, observations and the Cramér-Rao tip-error floor.
#include "tests/support/synthetic_rig.h"

#include <Eigen/Dense>
#include <Eigen/Geometry>
#include <cmath>

namespace station::testing {
namespace {

constexpr double kDegToRad = M_PI / 180.0;

Eigen::Matrix3d LookAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target) {
  // Camera axes: z forward, x right, y down (OpenCV), world z up.
  const Eigen::Vector3d z = (target - eye).normalized();
  Eigen::Vector3d x = z.cross(Eigen::Vector3d::UnitZ());
  if (x.norm() < 1e-6) x = Eigen::Vector3d::UnitX();
  x.normalize();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Matrix3d camera_from_world;
  camera_from_world.row(0) = x.transpose();
  camera_from_world.row(1) = y.transpose();
  camera_from_world.row(2) = z.transpose();
  return camera_from_world;
}

}  // namespace

core::Distortion PiCameraV2Distortion() { return {0.12, -0.25, 5e-4, -3e-4, 0.10}; }

Rig MakeRig(const RigOptions& o) {
  Rig rig;
  for (int i = 0; i < o.num_cameras; ++i) {
    const double azimuth = (-90.0 + (i - (o.num_cameras - 1) / 2.0) * o.spread_deg) * kDegToRad;
    const double elev = o.elevation_deg * kDegToRad;
    const Eigen::Vector3d eye =
        rig.workspace_centre + o.distance_mm * Eigen::Vector3d(std::cos(elev) * std::cos(azimuth),
                                                               std::cos(elev) * std::sin(azimuth),
                                                               std::sin(elev));
    core::Intrinsics in;
    in.width = o.width;
    in.height = o.height;
    in.K << o.focal_px, 0, (o.width - 1) / 2.0 + 3.5, 0, o.focal_px * 1.002,
        (o.height - 1) / 2.0 - 2.5, 0, 0, 1;
    if (o.distortion) in.distortion = PiCameraV2Distortion();
    core::RigidTransform camera_from_world;
    camera_from_world.rotation = LookAt(eye, rig.workspace_centre);
    camera_from_world.translation = -camera_from_world.rotation * eye;
    const char* names[] = {"left", "right", "top", "back", "cam5", "cam6", "cam7", "cam8"};
    rig.cameras.push_back(core::Camera::FromModel(i < 8 ? names[i] : "cam" + std::to_string(i + 1),
                                                  in, camera_from_world));
  }
  return rig;
}

core::Calibration RigCalibration(const Rig& rig) { return core::Calibration{rig.cameras}; }

core::PointSet ThesisFrame() {
  core::PointSet set;
  const double table1[12][3] = {{114.2, 11.4, -36.0},  {267.4, 10.6, -37.3}, {421.2, 11.4, -35.8},
                                {121.9, -16.2, 23.4},  {274.3, -15.7, 22.8}, {418.2, -16.0, 24.0},
                                {123.2, -18.9, 60.4},  {272.9, -20.3, 58.4}, {419.3, -20.4, 61.5},
                                {119.1, -49.0, 98.37}, {270.2, -48.7, 98.3}, {423.4, -48.6, 99.1}};
  for (int i = 0; i < 12; ++i)
    set.points[i + 1] = Eigen::Vector3d(table1[i][0], table1[i][1], table1[i][2]);
  return set;
}

core::RigidTransform RandomToolPose(const Rig& rig, std::mt19937& rng, double fraction) {
  std::uniform_real_distribution<double> u(-0.5, 0.5);
  std::uniform_real_distribution<double> angle(0.0, 2.0 * M_PI);
  std::uniform_real_distribution<double> tilt(0.0, 35.0 * kDegToRad);
  // The markers (the tracked part) fill the workspace; the tip follows.
  const Eigen::Vector3d markers_centre =
      rig.workspace_centre + fraction * rig.workspace_mm * Eigen::Vector3d(u(rng), u(rng), u(rng));
  // Tool +y (tip -> markers) points up, tilted, then spun about its own axis.
  const Eigen::Matrix3d up =
      Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitX()).toRotationMatrix();
  const Eigen::Vector3d tilt_axis(std::cos(angle(rng)), std::sin(angle(rng)), 0.0);
  const Eigen::Matrix3d R =
      Eigen::AngleAxisd(tilt(rng), tilt_axis.normalized()).toRotationMatrix() *
      Eigen::AngleAxisd(angle(rng), Eigen::Vector3d::UnitZ()).toRotationMatrix() * up;
  const Eigen::Vector3d centroid_in_tool(0.0, 198.1, 16.553);  // mean of the probe's markers
  return {R, markers_centre - R * centroid_in_tool};
}

core::RigidTransform ScriptedToolPose(const Rig& rig, double t) {
  const double a = 0.3 * rig.workspace_mm;
  const Eigen::Vector3d tip =
      rig.workspace_centre + Eigen::Vector3d(a * std::sin(0.5 * t), 0.5 * a * std::sin(1.0 * t),
                                             0.3 * a * std::sin(0.3 * t));
  const Eigen::Matrix3d up =
      Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitX()).toRotationMatrix();
  const Eigen::Matrix3d R =
      Eigen::AngleAxisd(0.3 * std::sin(0.7 * t), Eigen::Vector3d::UnitX()).toRotationMatrix() *
      Eigen::AngleAxisd(0.4 * std::sin(0.4 * t), Eigen::Vector3d::UnitZ()).toRotationMatrix() * up;
  return {R, tip};
}

std::map<int, Eigen::Vector2d> ObservePoints(const core::Camera& camera,
                                             const std::map<int, Eigen::Vector3d>& points,
                                             double noise_px, std::mt19937& rng) {
  std::normal_distribution<double> noise(0.0, noise_px);
  std::map<int, Eigen::Vector2d> out;
  for (const auto& [id, p] : points) {
    auto px = camera.Project(p);
    if (!px) continue;
    Eigen::Vector2d noisy = *px;
    if (noise_px > 0) noisy += Eigen::Vector2d(noise(rng), noise(rng));
    if (camera.Contains(noisy)) out[id] = noisy;
  }
  return out;
}

std::map<int, Eigen::Vector2d> ObserveMarkers(const core::Camera& camera,
                                              const core::ToolDefinition& tool,
                                              const core::RigidTransform& world_from_tool,
                                              double noise_px, std::mt19937& rng) {
  std::map<int, Eigen::Vector3d> world;
  for (const auto& [id, p] : tool.markers_in_tool) world[id] = world_from_tool * p;
  return ObservePoints(camera, world, noise_px, rng);
}

double TipErrorFloorMm(const std::vector<core::Camera>& cameras, const core::ToolDefinition& tool,
                       const core::RigidTransform& pose, double noise_px) {
  // Pose perturbation: world_from_tool(d) = (exp([w]) R, t + v), d = (w, v).
  auto perturbed = [&](const Eigen::Matrix<double, 6, 1>& d) {
    core::RigidTransform p = pose;
    const double angle = d.head<3>().norm();
    if (angle > 0)
      p.rotation = Eigen::AngleAxisd(angle, d.head<3>() / angle).toRotationMatrix() * pose.rotation;
    p.translation += d.tail<3>();
    return p;
  };
  const size_t rows = 2 * cameras.size() * tool.markers_in_tool.size();
  Eigen::MatrixXd J(rows, 6);
  constexpr double h = 1e-6;
  for (int k = 0; k < 6; ++k) {
    Eigen::Matrix<double, 6, 1> dp = Eigen::Matrix<double, 6, 1>::Zero(), dm = dp;
    dp(k) = h;
    dm(k) = -h;
    const core::RigidTransform pp = perturbed(dp), pm = perturbed(dm);
    Eigen::Index row = 0;
    for (const auto& cam : cameras) {
      for (const auto& [id, m] : tool.markers_in_tool) {
        const auto a = cam.Project(pp * m), b = cam.Project(pm * m);
        J.block<2, 1>(row, k) =
            (a && b) ? Eigen::Vector2d((*a - *b) / (2 * h)) : Eigen::Vector2d::Zero();
        row += 2;
      }
    }
  }
  const Eigen::Matrix<double, 6, 6> covariance =
      noise_px * noise_px * (J.transpose() * J).inverse();
  // Tip = exp([w]) R tip_tool + t + v  =>  d tip / d(w, v) = [-[R tip_tool]x, I].
  const Eigen::Vector3d r = pose.rotation * tool.tip_in_tool;
  Eigen::Matrix<double, 3, 6> Jtip;
  Eigen::Matrix3d skew;
  skew << 0, -r.z(), r.y(), r.z(), 0, -r.x(), -r.y(), r.x(), 0;
  Jtip << -skew, Eigen::Matrix3d::Identity();
  return std::sqrt((Jtip * covariance * Jtip.transpose()).trace());
}

}  // namespace station::testing
