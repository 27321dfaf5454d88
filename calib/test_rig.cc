// Synthetic rig for the calib tests.
#include "calib/test_rig.h"

#include <cmath>

#include "tests/support/synthetic_rig.h"

namespace station::calib::testing {

core::Intrinsics PiCameraV2Intrinsics() {
  core::Intrinsics in;
  in.width = 1920;
  in.height = 1080;
  in.K << 1400.0, 0.0, 963.5, 0.0, 1401.5, 538.2, 0.0, 0.0, 1.0;
  in.distortion = {0.14, -0.32, 0.0009, -0.0006, 0.15};
  return in;
}

core::RigidTransform LookAt(const Eigen::Vector3d& centre, const Eigen::Vector3d& target,
                            const Eigen::Vector3d& up) {
  const Eigen::Vector3d z = (target - centre).normalized();
  const Eigen::Vector3d x = z.cross(up).normalized();  // image u to the right
  const Eigen::Vector3d y = z.cross(x);                // image v down
  core::RigidTransform t;
  t.rotation.row(0) = x.transpose();
  t.rotation.row(1) = y.transpose();
  t.rotation.row(2) = z.transpose();
  t.translation = -t.rotation * centre;
  return t;
}

Eigen::Vector3d WorkspaceCentre() { return {270.0, -20.0, 30.0}; }

std::vector<core::Camera> MakeRig(int n, double distance_mm, const core::Intrinsics& intrinsics) {
  std::vector<core::Camera> cams;
  const Eigen::Vector3d target = WorkspaceCentre();
  for (int i = 0; i < n; ++i) {
    // Spread over 60 deg for two cameras, around the volume for more; all
    // above the frame (the thesis' cameras look down at it from the front).
    const double span = n <= 2 ? 60.0 : 200.0;
    const double az = (n == 1 ? 0.0 : -span / 2 + span * i / (n - 1)) * M_PI / 180.0;
    const double el = 35.0 * M_PI / 180.0;
    const Eigen::Vector3d dir(std::sin(az) * std::cos(el), std::cos(az) * std::cos(el),
                              std::sin(el));
    const Eigen::Vector3d centre = target + distance_mm * dir;
    cams.push_back(
        core::Camera::FromModel("cam" + std::to_string(i), intrinsics, LookAt(centre, target)));
  }
  return cams;
}

core::PointSet ThesisFrame() { return ::station::testing::ThesisFrame(); }

core::PointObservations Observe(const core::Camera& camera, const core::PointSet& points,
                                double noise_px, std::mt19937& rng) {
  core::PointObservations obs;
  obs.camera = camera.name();
  obs.width = camera.width();
  obs.height = camera.height();
  obs.points = ::station::testing::ObservePoints(camera, points.points, noise_px, rng);
  return obs;
}

// A recording: the wand waved through the 50 cm workspace at 30 fps, each
// camera's capture offset by a few ms, raw pixels with `noise_px` noise.
// `planar` keeps the wand in one horizontal plane (degenerate motion).
std::vector<core::FrameMessage> WandRecording(const std::vector<core::Camera>& rig, double wand_mm,
                                              int instants, double noise_px, unsigned seed,
                                              bool planar, int visible_cameras) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::normal_distribution<double> noise(0.0, noise_px);
  std::vector<core::FrameMessage> frames;
  for (int i = 0; i < instants; ++i) {
    const Eigen::Vector3d mid =
        testing::WorkspaceCentre() +
        Eigen::Vector3d(u(rng) * 200, u(rng) * 200, planar ? 0.0 : u(rng) * 200);
    Eigen::Vector3d dir(u(rng), u(rng), planar ? 0.0 : u(rng));
    dir.normalize();
    const Eigen::Vector3d a = mid + dir * (wand_mm / 2), b = mid - dir * (wand_mm / 2);
    for (size_t c = 0; c < rig.size(); ++c) {
      core::FrameMessage f;
      f.camera = rig[c].name();
      f.seq = i;
      f.t_us = 1'000'000 + i * 33'333 + static_cast<int64_t>(c) * 4'000;
      if (visible_cameras < 0 || static_cast<int>(c) < visible_cameras) {
        int id = 1;
        for (const auto& p : {a, b}) {
          auto px = rig[c].Project(p);
          if (px && rig[c].Contains(*px)) {
            f.markers.push_back({id, px->x() + noise(rng), px->y() + noise(rng), 40.0});
          }
          ++id;
        }
      }
      frames.push_back(f);
    }
  }
  return frames;
}

std::filesystem::path MakeTempDir(const std::string& prefix) {
  std::random_device rd;
  for (int attempt = 0; attempt < 100; ++attempt) {
    const auto dir = std::filesystem::temp_directory_path() / (prefix + "-" + std::to_string(rd()));
    if (std::filesystem::create_directory(dir)) return dir;
  }
  throw std::runtime_error("cannot create a temp folder");
}

}  // namespace station::calib::testing
