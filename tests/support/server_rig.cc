// Synthetic rig for the server's tests and benchmark.
#include "tests/support/server_rig.h"

#include <Eigen/Dense>
#include <Eigen/Geometry>
#include <cmath>

namespace station::testing {

ServerRig MakeServerRig(const ServerRigOptions& o) {
  ServerRig rig;
  rig.tool = core::ThesisProbe();
  const double deg = M_PI / 180.0;
  for (int i = 0; i < o.num_cameras; ++i) {
    const double az = (i - 0.5 * (o.num_cameras - 1)) * o.spread_deg * deg - M_PI / 2;
    const double el = o.elevation_deg * deg;
    const Eigen::Vector3d centre =
        rig.workspace_centre + o.distance_mm * Eigen::Vector3d(std::cos(el) * std::cos(az),
                                                               std::cos(el) * std::sin(az),
                                                               std::sin(el));
    // Camera axes: z towards the workspace, x to the right, y down (OpenCV).
    const Eigen::Vector3d z = (rig.workspace_centre - centre).normalized();
    const Eigen::Vector3d x = z.cross(Eigen::Vector3d::UnitZ()).normalized();
    const Eigen::Vector3d y = z.cross(x);
    Eigen::Matrix3d camera_from_world_r;
    camera_from_world_r.row(0) = x.transpose();
    camera_from_world_r.row(1) = y.transpose();
    camera_from_world_r.row(2) = z.transpose();
    core::Intrinsics in;
    in.width = o.width;
    in.height = o.height;
    in.K << o.focal_px, 0, (o.width - 1) / 2.0, 0, o.focal_px, (o.height - 1) / 2.0, 0, 0, 1;
    if (o.distortion) in.distortion = {-0.12, 0.05, 0.0005, -0.0003, 0.0};
    const std::string name =
        o.num_cameras == 2 ? (i == 0 ? "left" : "right") : "cam" + std::to_string(i);
    rig.cameras.push_back(core::Camera::FromModel(
        name, in, core::RigidTransform{camera_from_world_r, -camera_from_world_r * centre}, 0.25));
  }
  return rig;
}

core::Calibration ServerRigCalibration(const ServerRig& rig) {
  return core::Calibration{rig.cameras};
}

core::RigidTransform ScriptedProbePose(const ServerRig& rig, double t_s) {
  const double w = 2.0 * M_PI / 8.0;  // one figure-eight every 8 s
  const Eigen::Vector3d tip =
      rig.workspace_centre + Eigen::Vector3d(80.0 * std::sin(w * t_s), 50.0 * std::sin(2 * w * t_s),
                                             30.0 * std::sin(0.5 * w * t_s));
  // Tool y axis (the shaft, tip to markers) mostly up; marker plane towards the cameras.
  const Eigen::Matrix3d r =
      (Eigen::AngleAxisd(0.3 * std::sin(0.7 * t_s), Eigen::Vector3d::UnitZ()) *
       Eigen::AngleAxisd(M_PI / 2 + 0.2 * std::sin(0.5 * t_s), Eigen::Vector3d::UnitX()))
          .toRotationMatrix();
  return core::RigidTransform{r, tip - r * rig.tool.tip_in_tool};
}

core::FrameMessage ObserveFrame(const ServerRig& rig, size_t camera,
                                const core::RigidTransform& world_from_tool, int64_t seq,
                                int64_t t_us, double noise_px, std::mt19937& rng) {
  std::normal_distribution<double> noise(0.0, noise_px);
  const core::Camera& c = rig.cameras.at(camera);
  core::FrameMessage f;
  f.camera = c.name();
  f.seq = seq;
  f.t_us = t_us;
  for (const auto& [id, p] : rig.tool.markers_in_tool) {
    auto px = c.Project(world_from_tool * p);
    if (!px) continue;
    Eigen::Vector2d noisy = *px;
    if (noise_px > 0) noisy += Eigen::Vector2d(noise(rng), noise(rng));
    if (!c.Contains(noisy)) continue;
    f.markers.push_back({id, noisy.x(), noisy.y(), 300.0});
  }
  return f;
}

}  // namespace station::testing
