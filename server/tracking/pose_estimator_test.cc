// Tests of the pose estimator on synthetic cameras against ground truth:
// accuracy, outlier views, invisible tools, the filter, options validation.
#include "server/tracking/pose_estimator.h"

#include <gtest/gtest.h>

#include <random>

#include "tests/support/synthetic_rig.h"

namespace station::server::tracking {
namespace {

using testing::ObserveFrame;
using testing::ScriptedProbePose;

FrameSet Observe(const testing::Rig& rig, const core::RigidTransform& pose, int64_t t_us,
                 double noise_px, std::mt19937& rng) {
  FrameSet set;
  set.t_us = t_us;
  for (size_t c = 0; c < rig.cameras.size(); ++c) {
    TimedFrame f;
    f.camera_index = c;
    f.frame = ObserveFrame(rig, c, pose, 0, t_us, noise_px, rng);
    set.frames.push_back(std::move(f));
  }
  return set;
}

PoseEstimatorOptions Raw() {
  PoseEstimatorOptions o;
  o.filter = false;
  return o;
}

TEST(PoseEstimator, ExactObservationsGiveTheExactPose) {
  const auto rig = testing::MakeRig(testing::ServerRigOptions());
  PoseEstimator estimator(rig.cameras, rig.tool, Raw());
  std::mt19937 rng(1);
  for (int i = 0; i < 20; ++i) {
    const auto truth = ScriptedProbePose(rig, i * 0.4);
    const auto set = Observe(rig, truth, i * 10000, 0.0, rng);
    for (const auto& f : set.frames) ASSERT_EQ(f.frame.markers.size(), 4u) << "marker out of view";
    const auto pose = estimator.Estimate(set);
    ASSERT_TRUE(pose.visible);
    EXPECT_LT((pose.tip - truth * rig.tool.tip_in_tool).norm(), 1e-3);
    EXPECT_LT(pose.rotation.angularDistance(Eigen::Quaterniond(truth.rotation)), 1e-5);
    EXPECT_LT(pose.rms_mm, 1e-3);
    EXPECT_EQ(pose.cameras, (std::vector<std::string>{"left", "right"}));
    EXPECT_EQ(pose.markers.size(), 4u);
  }
}

TEST(PoseEstimator, NoisyObservationsStayWithinAMillimetre) {
  const unsigned seed = 99;
  std::mt19937 rng(seed);
  const auto rig = testing::MakeRig(testing::ServerRigOptions());
  PoseEstimator estimator(rig.cameras, rig.tool, Raw());
  double sum2 = 0;
  const int n = 200;
  for (int i = 0; i < n; ++i) {
    const auto truth = ScriptedProbePose(rig, i * 0.05);
    const auto pose = estimator.Estimate(Observe(rig, truth, i * 10000, 0.5, rng));
    ASSERT_TRUE(pose.visible) << "seed " << seed;
    sum2 += (pose.tip - truth * rig.tool.tip_in_tool).squaredNorm();
  }
  EXPECT_LT(std::sqrt(sum2 / n), 1.0) << "seed " << seed;
}

TEST(PoseEstimator, RejectsAnOutlierViewWithThreeCameras) {
  const auto rig = testing::MakeRig(testing::ServerRigOptions(3));
  std::mt19937 rng(5);
  const auto truth = ScriptedProbePose(rig, 1.0);
  FrameSet set = Observe(rig, truth, 0, 0.2, rng);
  set.frames[2].frame.markers[1].u += 25.0;  // a stray blob in camera 2
  PoseEstimator estimator(rig.cameras, rig.tool, Raw());
  EstimateDetails details;
  const auto pose = estimator.Estimate(set, &details);
  ASSERT_TRUE(pose.visible);
  EXPECT_EQ(details.views_rejected, 1);
  EXPECT_LT((pose.tip - truth * rig.tool.tip_in_tool).norm(), 1.0);
  EXPECT_EQ(pose.cameras.size(), 3u);  // camera 2 still contributes its other markers
}

TEST(PoseEstimator, InvisibleWithOneCameraOrTooFewMarkers) {
  const auto rig = testing::MakeRig(testing::ServerRigOptions());
  std::mt19937 rng(3);
  PoseEstimator estimator(rig.cameras, rig.tool, Raw());
  const auto truth = ScriptedProbePose(rig, 0.0);
  FrameSet one = Observe(rig, truth, 0, 0.0, rng);
  one.frames.pop_back();
  EXPECT_FALSE(estimator.Estimate(one).visible);
  FrameSet few = Observe(rig, truth, 0, 0.0, rng);
  for (auto& f : few.frames) f.frame.markers.resize(2);
  EXPECT_FALSE(estimator.Estimate(few).visible);
  FrameSet empty;
  EXPECT_FALSE(estimator.Estimate(empty).visible);
}

TEST(PoseEstimator, GatesOnFitRms) {
  // A marker moved consistently in both views triangulates fine but does not
  // fit the tool; with only 3 markers seen there is nothing to drop.
  const auto rig = testing::MakeRig(testing::ServerRigOptions());
  std::mt19937 rng(3);
  const auto truth = ScriptedProbePose(rig, 0.0);
  core::ToolDefinition bent = rig.tool;
  bent.markers_in_tool[2] += Eigen::Vector3d(0, 0, 12.0);
  testing::Rig bent_rig = rig;
  bent_rig.tool = bent;
  FrameSet set = Observe(bent_rig, truth, 0, 0.0, rng);
  for (auto& f : set.frames) f.frame.markers.erase(f.frame.markers.begin() + 3);
  PoseEstimatorOptions o = Raw();
  o.fit.max_rms_mm = 1.0;
  PoseEstimator estimator(rig.cameras, rig.tool, o);
  EXPECT_FALSE(estimator.Estimate(set).visible);
}

TEST(PoseEstimator, FilterReducesJitterOfAStillTool) {
  const unsigned seed = 17;
  std::mt19937 rng(seed);
  const auto rig = testing::MakeRig(testing::ServerRigOptions());
  PoseEstimator raw(rig.cameras, rig.tool, Raw());
  PoseEstimator filtered(rig.cameras, rig.tool, PoseEstimatorOptions{});
  const auto truth = ScriptedProbePose(rig, 2.0);
  const Eigen::Vector3d tip = truth * rig.tool.tip_in_tool;
  double raw2 = 0, filtered2 = 0;
  for (int i = 0; i < 300; ++i) {
    const auto set = Observe(rig, truth, 1'765'000'000'000'000 + i * 16667, 0.5, rng);
    const auto a = raw.Estimate(set), b = filtered.Estimate(set);
    ASSERT_TRUE(a.visible && b.visible);
    if (i < 60) continue;
    raw2 += (a.tip - tip).squaredNorm();
    filtered2 += (b.tip - tip).squaredNorm();
  }
  EXPECT_LT(filtered2, 0.5 * raw2) << "seed " << seed;
}

TEST(PoseEstimatorOptions, RejectsBadValues) {
  EXPECT_TRUE(PoseEstimatorOptions{}.Validate().ok());
  PoseEstimatorOptions o;
  o.outlier_factor = 0.5;
  EXPECT_FALSE(o.Validate().ok());
  o = {};
  o.fit.max_rms_mm = 0;
  EXPECT_FALSE(o.Validate().ok());
  o = {};
  o.tip_filter.min_cutoff_hz = -1;
  EXPECT_FALSE(o.Validate().ok());
  o = {};
  o.max_marker_rms_px = 0;
  EXPECT_FALSE(o.Validate().ok());
}

}  // namespace
}  // namespace station::server::tracking
