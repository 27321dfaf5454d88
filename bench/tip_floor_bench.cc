// Which rig meets issue 13's tip targets (2 cameras <= 0.6 mm, 4 cameras
// <= 0.35 mm at 0.5 px centroid noise): the per-pose Cramér-Rao floor of
// the tip (which the maximum-likelihood pose reaches,
// core/reprojection_pose_test.cc) over random probe poses, for camera
// distance, focal length (a Pi camera mode) and workspace size, with the
// share of poses whose markers every camera keeps in its image. The
// calibration adds to this floor (docs/calibration.md, the error budget).
// --write-rig DIR writes the recommended rig (RecommendedRig) as DIR's
// calibration-hip.json and calibration-hip-4cam.json.
//   tip_floor_bench [--noise PX] [--poses N] [--seed S] [--write-rig DIR]
#include <CLI/CLI.hpp>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "core/files.h"
#include "core/io/file_io.h"
#include "tests/support/synthetic_rig.h"

namespace {

using namespace station;

struct RigChoice {
  std::string what;
  double focal_px;
  double distance_mm;
  double workspace_mm;  // side of the cube the markers' centre moves in
};

// Every marker inside every camera's image, 20 px from its border.
bool AllMarkersSeen(const testing::Rig& rig, const core::RigidTransform& pose) {
  for (const auto& cam : rig.cameras) {
    for (const auto& [id, m] : rig.tool.markers_in_tool) {
      auto px = cam.Project(pose * m);
      if (!px || px->x() < 20 || px->y() < 20 || px->x() > cam.width() - 20 ||
          px->y() > cam.height() - 20)
        return false;
    }
  }
  return true;
}

testing::RigOptions OptionsOf(const RigChoice& choice, int cameras) {
  testing::RigOptions options;
  options.num_cameras = cameras;
  options.focal_px = choice.focal_px;
  options.distance_mm = choice.distance_mm;
  return options;
}

// The rig docs/calibration.md recommends for a hip phantom.
const RigChoice kRecommended = {"Pi Camera V2 full view, 550 mm, hip phantom", 1593, 550, 250};

int WriteRigs(const std::filesystem::path& dir) {
  for (int cameras : {2, 4}) {
    const auto rig = testing::MakeRig(OptionsOf(kRecommended, cameras));
    const auto path = dir / (cameras == 2 ? "calibration-hip.json" : "calibration-hip-4cam.json");
    if (auto s = core::WriteFileAtomic(path, core::EncodeCalibration(testing::RigCalibration(rig)));
        !s.ok()) {
      std::fprintf(stderr, "tip_floor_bench: %s\n", s.error().message.c_str());
      return 1;
    }
    std::printf("wrote %s\n", path.c_str());
  }
  return 0;
}

void Row(const RigChoice& choice, int cameras, double noise_px, int poses, unsigned seed) {
  testing::Rig rig = testing::MakeRig(OptionsOf(choice, cameras));
  rig.workspace_mm = choice.workspace_mm;
  std::mt19937 rng(seed);
  double ss = 0;
  int seen = 0;
  for (int i = 0; i < poses; ++i) {
    const core::RigidTransform pose = testing::RandomToolPose(rig, rng, 1.0);
    if (!AllMarkersSeen(rig, pose)) continue;
    const double floor = testing::TipErrorFloorMm(rig.cameras, rig.tool, pose, noise_px);
    ss += floor * floor;
    ++seen;
  }
  std::printf("| %-44s | %d | %4.0f | %3.0f | %3.0f | %3.0f%% | %s |\n", choice.what.c_str(),
              cameras, choice.focal_px, choice.distance_mm, choice.workspace_mm,
              100.0 * seen / poses,
              seen ? std::to_string(std::sqrt(ss / seen)).substr(0, 5).c_str() : "-");
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"per-pose tip floor of candidate rigs (issue 13's targets)"};
  double noise_px = 0.5;
  int poses = 2000;
  unsigned seed = 1;
  app.add_option("--noise", noise_px, "centroid noise, px per axis")->capture_default_str();
  app.add_option("--poses", poses, "random probe poses per row")->capture_default_str();
  app.add_option("--seed", seed, "random seed")->capture_default_str();
  std::string rig_dir;
  app.add_option("--write-rig", rig_dir, "write the recommended rig's calibrations into DIR");
  CLI11_PARSE(app, argc, argv);
  if (!rig_dir.empty()) return WriteRigs(rig_dir);

  // f = 1920 / 2 / tan(HFOV / 2) for 1920x1080 frames.
  const std::vector<RigChoice> choices = {
      {"demo rig (f 1300 px, 73 deg)", 1300, 750, 400},
      {"Pi Camera V2 full view binned (62 deg)", 1593, 750, 400},
      {"demo rig, hip-phantom workspace", 1300, 750, 250},
      {"f 1300, cameras at 550 mm, hip phantom", 1300, 550, 250},
      {"f 1300, cameras at 500 mm, hip phantom", 1300, 500, 250},
      {"Pi Camera V2 full view, 650 mm, hip phantom", 1593, 650, 250},
      kRecommended,
      {"Pi Camera V2 1080p crop (39 deg), 750 mm", 2714, 750, 250},
      {"Pi Camera V2 1080p crop (39 deg), 650 mm", 2714, 650, 250},
  };
  std::printf("per-pose tip floor (Cramer-Rao, mm) at %.2f px, %d random poses per row\n\n",
              noise_px, poses);
  std::printf(
      "| rig | cameras | f px | distance mm | workspace mm | poses seen | tip floor mm |\n");
  std::printf("|---|---|---|---|---|---|---|\n");
  for (int cameras : {2, 4})
    for (const auto& c : choices) Row(c, cameras, noise_px, poses, seed);
  return 0;
}
