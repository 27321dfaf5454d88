// Tests of the drift watch and the one-camera re-solve against a synthetic
// rig whose camera 2 is bumped by 1 degree after calibration.
#include "server/tracking/drift_watch.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <random>

#include "server/tracking/camera_resolve.h"
#include "server/tracking/camera_resolve_pair.h"
#include "tests/support/synthetic_rig.h"

namespace station::server::tracking {
namespace {

constexpr double kDeg = M_PI / 180.0;

FrameSet Observe(const testing::Rig& truth, const core::RigidTransform& pose, int64_t t_us,
                 std::mt19937& rng) {
  FrameSet set;
  set.t_us = t_us;
  for (size_t c = 0; c < truth.cameras.size(); ++c) {
    TimedFrame f;
    f.camera_index = c;
    f.frame = testing::ObserveFrame(truth, c, pose, 0, t_us, 0.5, rng);
    set.frames.push_back(std::move(f));
  }
  return set;
}

TEST(DriftWatch, FlagsABumpedCameraAndTheResolveBringsItBack) {
  const unsigned seed = 77;
  std::mt19937 rng(seed);
  const auto rig = testing::MakeRig(testing::ServerRigOptions(3));  // the calibration
  const auto bumped = testing::BumpedCamera(rig, 2, 1.0);           // the world after the bump
  PoseEstimatorOptions raw;
  raw.filter = false;
  PoseEstimator estimator(rig.cameras, rig.tool, raw);
  DriftWatch watch(rig.cameras);
  const int64_t frame_us = 33'333;
  int64_t t = 1'000'000;
  // 5 s as calibrated, then 8 s bumped.
  for (int i = 0; i < 13 * 30; ++i, t += frame_us) {
    const bool after = i >= 5 * 30;
    const auto pose = testing::ScriptedProbePose(rig, i / 30.0);
    EstimateDetails d;
    if (!estimator.Estimate(Observe(after ? bumped : rig, pose, t, rng), &d).visible) continue;
    watch.Add(t, d.camera_residuals);
    if (i == 5 * 30 - 1) {
      EXPECT_TRUE(watch.Drifting().empty()) << "flagged before the bump, seed " << seed;
      for (const auto& s : watch.State()) EXPECT_LT(s.live_rms_px, 1.0) << s.name;
    }
  }
  const auto state = watch.State();
  EXPECT_EQ(watch.Drifting(), std::vector<size_t>{2}) << "seed " << seed;
  std::printf("after a 1 deg bump: live residual %.1f px (threshold %.2f px), others %.2f %.2f\n",
              state[2].live_rms_px, state[2].threshold_px, state[0].live_rms_px,
              state[1].live_rms_px);

  CameraResolveCollector collector(rig.cameras, rig.tool, 2, raw);
  for (int i = 0; i < 300; ++i)
    collector.Add(Observe(bumped, testing::RandomToolPose(rig, rng), i, rng));
  ASSERT_GE(collector.sightings().size(), 200u);
  auto solved = collector.Solve();
  ASSERT_TRUE(solved.ok()) << solved.error().message;
  const Eigen::Matrix3d error = solved->camera.camera_from_world().rotation *
                                bumped.cameras[2].camera_from_world().rotation.transpose();
  const double error_deg = Eigen::AngleAxisd(error).angle() / kDeg;
  const double centre_mm =
      (solved->camera.CentreInWorld() - bumped.cameras[2].CentreInWorld()).norm();
  std::printf("re-solve from %d views: %.2f -> %.2f px, rotation error %.3f deg, centre %.2f mm\n",
              solved->points, solved->rms_before_px, solved->rms_after_px, error_deg, centre_mm);
  EXPECT_GT(solved->rms_before_px, 10.0);
  EXPECT_LT(solved->rms_after_px, 1.0);  // 0.5 px blobs: ~0.7 px of 2-D error, plus the pose's
  EXPECT_LT(error_deg, 0.1) << "seed " << seed;
  EXPECT_NEAR(solved->rotation_change_deg, 1.0, 0.1);

  // With the re-solved camera the watch quietens.
  auto fixed_cameras = rig.cameras;
  fixed_cameras[2] = solved->camera;
  PoseEstimator fixed(fixed_cameras, rig.tool, raw);
  EstimateDetails d;
  ASSERT_TRUE(
      fixed.Estimate(Observe(bumped, testing::ScriptedProbePose(rig, 2.0), t, rng), &d).visible);
  EXPECT_LT(d.camera_residuals[2].rms_px, 1.5);
}

// A 2-camera rig: the other camera alone poses the tool (monocular PnP),
// and the joint adjustment recovers the bumped camera against the truth.
TEST(CameraResolve, ReSolvesABumpedCameraOfATwoCameraRig) {
  std::mt19937 rng(78);
  const auto rig = testing::MakeRig(testing::ServerRigOptions(2));
  const auto bumped = testing::BumpedCamera(rig, 1, 1.0);
  CameraResolveCollector collector(rig.cameras, rig.tool, 1);
  for (int i = 0; i < 300; ++i)
    collector.Add(Observe(bumped, testing::RandomToolPose(rig, rng), i, rng));
  ASSERT_GE(collector.pair_sightings().size(), 200u);
  auto solved = collector.Solve();
  ASSERT_TRUE(solved.ok()) << solved.error().message;
  const Eigen::Matrix3d error = solved->camera.camera_from_world().rotation *
                                bumped.cameras[1].camera_from_world().rotation.transpose();
  const double error_deg = Eigen::AngleAxisd(error).angle() / kDeg;
  const double centre_mm =
      (solved->camera.CentreInWorld() - bumped.cameras[1].CentreInWorld()).norm();
  std::printf(
      "2-camera re-solve from %d views: %.2f -> %.2f px, rotation error %.4f deg, "
      "centre %.2f mm\n",
      solved->points, solved->rms_before_px, solved->rms_after_px, error_deg, centre_mm);
  EXPECT_GT(solved->rms_before_px, 10.0);
  // 0.5 px blobs: the joint fit leaves the noise, ~0.7 px of 2-D error.
  EXPECT_LT(solved->rms_after_px, 0.8);
  EXPECT_NEAR(solved->rotation_change_deg, 1.0, 0.05);
  EXPECT_LT(error_deg, 0.02);
  EXPECT_LT(centre_mm, 1.0);

  // Tracking with the re-solved camera: the tip against the truth.
  auto fixed_cameras = rig.cameras;
  fixed_cameras[1] = solved->camera;
  PoseEstimatorOptions raw;
  raw.filter = false;
  PoseEstimator fixed(fixed_cameras, rig.tool, raw), truth(bumped.cameras, rig.tool, raw);
  double sum2 = 0, truth_sum2 = 0;
  int n = 0;
  for (int i = 0; i < 100; ++i) {
    const auto pose = testing::RandomToolPose(rig, rng);
    const auto set = Observe(bumped, pose, i, rng);
    EstimateDetails a, b;
    if (!fixed.Estimate(set, &a).visible || !truth.Estimate(set, &b).visible) continue;
    const Eigen::Vector3d tip = pose * rig.tool.tip_in_tool;
    sum2 += (*a.world_from_tool * rig.tool.tip_in_tool - tip).squaredNorm();
    truth_sum2 += (*b.world_from_tool * rig.tool.tip_in_tool - tip).squaredNorm();
    ++n;
  }
  ASSERT_GE(n, 80);
  const double rms = std::sqrt(sum2 / n), truth_rms = std::sqrt(truth_sum2 / n);
  std::printf("tip RMS with the re-solved camera %.3f mm, with the true one %.3f mm\n", rms,
              truth_rms);
  EXPECT_LT(rms, truth_rms + 0.2);
}

TEST(CameraResolve, TwoCameraReSolveRefusesTooFewPosedInstants) {
  const auto rig = testing::MakeRig(testing::ServerRigOptions(2));
  PairSighting few;  // 3 reference markers: no monocular pose
  few.reference_px = {{1, {900, 500}}, {2, {950, 500}}, {3, {1000, 520}}};
  few.resolve_px = {{1, {800, 500}}};
  auto r = ResolveCameraPoseFromPair(rig.cameras[1], rig.cameras[0], rig.tool,
                                     std::vector<PairSighting>(50, few));
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error().message.find("0 of 50 instants posed by"), std::string::npos)
      << r.error().message;
}

TEST(DriftWatch, IgnoresABriefSpike) {
  const auto rig = testing::MakeRig(testing::ServerRigOptions(2));
  DriftWatch watch(rig.cameras);
  for (int i = 0; i < 300; ++i) {
    const double spike = (i >= 100 && i < 130) ? 20.0 : 0.4;  // 1 s of a wrong blob
    watch.Add(i * 33'333, {{4, 0.4}, {4, spike}});
    EXPECT_TRUE(watch.Drifting().empty()) << i;
  }
}

TEST(CameraResolve, RefusesTooLittleEvidence) {
  const auto rig = testing::MakeRig(testing::ServerRigOptions(2));
  EXPECT_FALSE(ResolveCameraPose(rig.cameras[0], rig.tool, {}).ok());
  const auto dlt = core::Camera::FromProjection("x", 1920, 1080, rig.cameras[0].ideal_projection());
  EXPECT_FALSE(ResolveCameraPose(dlt, rig.tool, std::vector<ToolSighting>(30)).ok());
  DriftWatchOptions o;
  o.factor = 0.5;
  EXPECT_FALSE(o.Validate().ok());
}

}  // namespace
}  // namespace station::server::tracking
