// The geometric pipeline (undistort, triangulate, rigid fit) on the synthetic
// rig with exact calibration reaches the Cramér-Rao floor of the tip error.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>

#include "core/rigid_fit.h"
#include "core/triangulation.h"
#include "tests/support/synthetic_rig.h"

namespace station {
namespace {

struct Accuracy {
  double tip_rms_mm = 0;
  double floor_rms_mm = 0;
  int posed = 0;
};

Accuracy Measure(int num_cameras, double noise_px, int trials, uint32_t seed) {
  const auto rig = testing::MakeRig({.num_cameras = num_cameras});
  const core::ToolDefinition probe = core::ThesisProbe();
  std::mt19937 rng(seed);
  double err2 = 0, floor2 = 0;
  Accuracy acc;
  for (int trial = 0; trial < trials; ++trial) {
    const core::RigidTransform pose = testing::RandomToolPose(rig, rng);
    std::map<int, std::vector<core::ViewObservation>> views;
    for (const auto& cam : rig.cameras) {
      for (const auto& [id, raw] : testing::ObserveMarkers(cam, probe, pose, noise_px, rng)) {
        auto ideal = cam.Undistort(raw);
        if (ideal.ok()) views[id].push_back({cam.ideal_projection(), *ideal});
      }
    }
    std::map<int, Eigen::Vector3d> markers;
    for (const auto& [id, v] : views) {
      if (auto t = core::Triangulate(v)) markers[id] = t->point_in_world;
    }
    auto fit = core::FitTool(probe, markers);
    if (!fit) continue;
    ++acc.posed;
    err2 += (fit->tip_in_world - pose.translation).squaredNorm();
    floor2 += std::pow(testing::TipErrorFloorMm(rig.cameras, probe, pose, noise_px), 2);
  }
  acc.tip_rms_mm = std::sqrt(err2 / acc.posed);
  std::printf("%d cameras: tip RMS %.3f mm, Cramer-Rao floor %.3f mm, %d/%d posed\n", num_cameras,
              acc.tip_rms_mm, std::sqrt(floor2 / acc.posed), acc.posed, trials);
  acc.floor_rms_mm = std::sqrt(floor2 / acc.posed);
  return acc;
}

TEST(TrackingAccuracy, TwoCamerasStayNearTheNoiseFloor) {
  const Accuracy a = Measure(2, 0.5, 400, 42);
  EXPECT_GE(a.posed, 390);
  // Per-marker triangulation then Umeyama is not the joint ML estimator, so
  // allow 30% above the Cramér-Rao bound; a distortion or sign error would
  // give millimetres.
  EXPECT_LT(a.tip_rms_mm, 1.3 * a.floor_rms_mm) << "floor " << a.floor_rms_mm;
  EXPECT_GT(a.tip_rms_mm, 0.9 * a.floor_rms_mm) << "below the Cramér-Rao bound: the test is broken";
  EXPECT_LT(a.tip_rms_mm, 1.0);  // sub-millimetre, as the product promises
}

TEST(TrackingAccuracy, FourCamerasAreMoreAccurateThanTwo) {
  const Accuracy two = Measure(2, 0.5, 200, 7);
  const Accuracy four = Measure(4, 0.5, 200, 7);
  EXPECT_LT(four.tip_rms_mm, two.tip_rms_mm);
  EXPECT_LT(four.tip_rms_mm, 1.3 * four.floor_rms_mm);
}

TEST(TrackingAccuracy, IgnoringDistortionCostsMillimetres) {
  // The thesis' prototype used no lens model: with Pi-camera distortion that
  // alone is worth millimetres at the edge of the workspace.
  const auto rig = testing::MakeRig({.num_cameras = 2});
  const core::ToolDefinition probe = core::ThesisProbe();
  std::mt19937 rng(3);
  double err2 = 0;
  int n = 0;
  for (int trial = 0; trial < 200; ++trial) {
    const core::RigidTransform pose = testing::RandomToolPose(rig, rng);
    std::map<int, std::vector<core::ViewObservation>> views;
    for (const auto& cam : rig.cameras) {
      for (const auto& [id, raw] : testing::ObserveMarkers(cam, probe, pose, 0.5, rng)) {
        views[id].push_back({cam.ideal_projection(), raw});  // raw pixels, no undistortion
      }
    }
    std::map<int, Eigen::Vector3d> markers;
    for (const auto& [id, v] : views) {
      if (auto t = core::Triangulate(v)) markers[id] = t->point_in_world;
    }
    core::ToolFitOptions loose;
    loose.max_rms_mm = 100;
    if (auto fit = core::FitTool(probe, markers, loose)) {
      err2 += (fit->tip_in_world - pose.translation).squaredNorm();
      ++n;
    }
  }
  EXPECT_GT(std::sqrt(err2 / n), 1.5);  // vs ~0.8 mm with the lens model
}

}  // namespace
}  // namespace station
