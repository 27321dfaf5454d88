// Tests of several tools sharing colour classes on the synthetic rig against
// ground truth: apart, crossing with occlusion, touching tips, one leaving
// the view; each tool's own filter; one tool exactly as PoseEstimator.
#include "server/tracking/multi_tool_estimator.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <string>

#include "tests/support/synthetic_rig.h"

namespace station::server::tracking {
namespace {

using testing::ObserveTools;
using testing::ScriptedProbePose;

const std::vector<core::ToolDefinition>& Tools() {
  static const std::vector<core::ToolDefinition> tools{core::ThesisProbe(), core::DemoScope()};
  return tools;
}

FrameSet ObserveSet(const testing::Rig& rig, const std::vector<core::RigidTransform>& poses,
                    int64_t t_us, double noise_px, std::mt19937& rng, double occlusion_px) {
  FrameSet set;
  set.t_us = t_us;
  for (size_t c = 0; c < rig.cameras.size(); ++c) {
    TimedFrame f;
    f.camera_index = c;
    f.frame = ObserveTools(rig, c, Tools(), poses, 0, t_us, noise_px, rng, occlusion_px);
    set.frames.push_back(std::move(f));
  }
  return set;
}

PoseEstimatorOptions Raw() {
  PoseEstimatorOptions o;
  o.filter = false;
  return o;
}

// The scope upright beside the probe, tilted `tilt_rad` about world y, its
// tip at `tip` (world mm); marker plane towards the cameras.
core::RigidTransform ScopePose(const Eigen::Vector3d& tip, double tilt_rad) {
  const Eigen::Matrix3d r = (Eigen::AngleAxisd(tilt_rad, Eigen::Vector3d::UnitY()) *
                             Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitX()))
                                .toRotationMatrix();
  return core::RigidTransform{r, tip};
}

// Per tool over a run: instants posed, tip errors, poses that landed on the
// other tool (a swap).
struct RunStats {
  int visible[2] = {0, 0};
  double sum2[2] = {0, 0};
  double max_mm[2] = {0, 0};
  int swapped = 0;
  int blobs = 0;  // blobs the cameras reported over the run
  double RmsMm(int t) const { return visible[t] ? std::sqrt(sum2[t] / visible[t]) : 0.0; }
};

void Score(const std::vector<core::PoseMessage>& poses,
           const std::vector<core::RigidTransform>& truth, RunStats& stats) {
  ASSERT_EQ(poses.size(), 2u);
  for (int t = 0; t < 2; ++t) {
    ASSERT_EQ(poses[t].tool, Tools()[t].name);
    if (!poses[t].visible) continue;
    const double e = (poses[t].tip - truth[t] * Tools()[t].tip_in_tool).norm();
    const double other = (poses[t].tip - truth[1 - t] * Tools()[1 - t].tip_in_tool).norm();
    if (other < e) ++stats.swapped;
    ++stats.visible[t];
    stats.sum2[t] += e * e;
    stats.max_mm[t] = std::max(stats.max_mm[t], e);
  }
}

// The probe on its figure-eight (slowly) while the scope sweeps across in
// front of it (20 mm nearer the cameras, 140 mm left to right), each marker
// hiding any other within `occlusion_px` behind it; with `hand`, a hand also
// hides a random blob of one camera (in turn) at every instant.
RunStats Crossing(const testing::Rig& rig, double noise_px, double occlusion_px, bool hand,
                  unsigned seed) {
  std::mt19937 rng(seed);
  MultiToolEstimator estimator(rig.cameras, Tools(), Raw());
  RunStats stats;
  const int n = 120;
  for (int i = 0; i < n; ++i) {
    const double s = static_cast<double>(i) / (n - 1);
    const std::vector<core::RigidTransform> truth{
        ScriptedProbePose(rig, i * 0.01),
        ScopePose(rig.workspace_centre + Eigen::Vector3d(-70 + 140 * s, -20, 30), 0.35)};
    FrameSet set = ObserveSet(rig, truth, i * 16'667, noise_px, rng, occlusion_px);
    auto& hidden = set.frames[static_cast<size_t>(i) % set.frames.size()].frame.markers;
    for (int k = 0; hand && k < 1 && !hidden.empty(); ++k) {
      std::uniform_int_distribution<size_t> pick(0, hidden.size() - 1);
      hidden.erase(hidden.begin() + static_cast<std::ptrdiff_t>(pick(rng)));
    }
    for (const auto& f : set.frames) stats.blobs += static_cast<int>(f.frame.markers.size());
    Score(estimator.Estimate(set), truth, stats);
  }
  return stats;
}

TEST(MultiToolEstimator, OneToolIsExactlyThePoseEstimator) {
  const auto rig = testing::MakeRig(testing::ServerRigOptions());
  std::mt19937 rng(3);
  MultiToolEstimator multi(rig.cameras, {rig.tool});
  PoseEstimator single(rig.cameras, rig.tool);
  for (int i = 0; i < 30; ++i) {
    FrameSet set;
    set.t_us = i * 16'667;
    for (size_t c = 0; c < rig.cameras.size(); ++c) {
      TimedFrame f;
      f.camera_index = c;
      f.frame =
          testing::ObserveFrame(rig, c, ScriptedProbePose(rig, i * 0.05), 0, set.t_us, 0.5, rng);
      set.frames.push_back(std::move(f));
    }
    const auto poses = multi.Estimate(set);
    const auto pose = single.Estimate(set);
    ASSERT_EQ(poses.size(), 1u);
    ASSERT_TRUE(pose.visible);
    EXPECT_EQ(poses[0].visible, pose.visible);
    EXPECT_EQ(poses[0].tip, pose.tip);  // the same filter state, bit for bit
  }
}

// Two tools sharing ids 1..4 apart in the workspace: both posed at every
// instant, within a millimetre RMS at 0.5 px noise (as one tool alone).
TEST(MultiToolEstimator, TwoToolsSharingColoursApart) {
  const unsigned seed = 7;
  std::mt19937 rng(seed);
  const auto rig = testing::MakeRig(testing::ServerRigOptions());
  MultiToolEstimator estimator(rig.cameras, Tools(), Raw());
  RunStats stats;
  for (int i = 0; i < 100; ++i) {
    const std::vector<core::RigidTransform> truth{
        ScriptedProbePose(rig, i * 0.05),
        ScopePose(rig.workspace_centre + Eigen::Vector3d(-150, 10, 0), -0.3)};
    Score(estimator.Estimate(ObserveSet(rig, truth, i * 16'667, 0.5, rng, 0.0)), truth, stats);
  }
  for (int t = 0; t < 2; ++t) {
    EXPECT_EQ(stats.visible[t], 100) << Tools()[t].name << " seed " << seed;
    EXPECT_LT(stats.RmsMm(t), 1.0) << Tools()[t].name << " seed " << seed;
  }
  EXPECT_EQ(stats.swapped, 0);
}

// Each tool looks near its last pose first (MultiToolEstimator::TryTool):
// when the tools trade places between two instants, the blobs near one's
// last pose are the other's, and tools jumping 67 mm find none near; both
// are still posed at once, right and never swapped (the full search).
TEST(MultiToolEstimator, ToolsTradingPlacesOrJumpingAreFoundAtOnce) {
  const unsigned seed = 5;
  std::mt19937 rng(seed);
  const auto rig = testing::MakeRig(testing::ServerRigOptions());
  MultiToolEstimator estimator(rig.cameras, Tools(), Raw());
  const Eigen::Vector3d left = rig.workspace_centre + Eigen::Vector3d(-75, 0, 0);
  const Eigen::Vector3d right = rig.workspace_centre + Eigen::Vector3d(75, 0, 0);
  const Eigen::Vector3d jump(0, 60, -30);
  RunStats stats;
  for (int i = 0; i < 60; ++i) {
    const bool traded = i >= 20;
    const Eigen::Vector3d offset = i >= 40 ? jump : Eigen::Vector3d::Zero();
    const std::vector<core::RigidTransform> truth{
        ScopePose((traded ? right : left) + offset, 0.2),
        ScopePose((traded ? left : right) + offset, -0.2)};
    Score(estimator.Estimate(ObserveSet(rig, truth, i * 16'667, 0.5, rng, 0.0)), truth, stats);
  }
  for (int t = 0; t < 2; ++t) {
    EXPECT_EQ(stats.visible[t], 60) << Tools()[t].name << " seed " << seed;
    EXPECT_LT(stats.RmsMm(t), 1.0) << Tools()[t].name << " seed " << seed;
    EXPECT_LT(stats.max_mm[t], 3.0) << Tools()[t].name << " seed " << seed;
  }
  EXPECT_EQ(stats.swapped, 0);
}

// Crossing in front of each other, markers hiding markers behind them (a
// 12.7 mm sphere is ~20 px at this distance) and a hand hiding a blob of one
// camera: never swapped, each posed with one-tool accuracy whenever it is
// posed, and most of the time.
TEST(MultiToolEstimator, CrossingAndOccludingNeverSwapped) {
  for (int cameras : {2, 3}) {
    const auto rig = testing::MakeRig(testing::ServerRigOptions(cameras));
    const RunStats clear = Crossing(rig, 0.5, 0.0, false, 11);
    const RunStats hidden = Crossing(rig, 0.5, 20.0, true, 11);
    for (int t = 0; t < 2; ++t) {
      SCOPED_TRACE(Tools()[t].name + " with " + std::to_string(cameras) + " cameras");
      EXPECT_EQ(clear.visible[t], 120);
      EXPECT_LT(clear.RmsMm(t), 1.0);
      EXPECT_GE(hidden.visible[t], 90);
      EXPECT_LT(hidden.RmsMm(t), 1.0);
      // A 3-marker fit seen by two cameras: up to ~3 mm at 0.5 px noise.
      EXPECT_LT(hidden.max_mm[t], 4.0);
    }
    EXPECT_EQ(clear.swapped, 0);
    EXPECT_EQ(hidden.swapped, 0);
    // Markers were hidden (the hand's 120, and some by the crossing).
    EXPECT_GT(clear.blobs - hidden.blobs, 120);
  }
}

// Tips touching (the scope tilted 40 degrees from the probe): both posed,
// one-tool accuracy.
TEST(MultiToolEstimator, TouchingTips) {
  const unsigned seed = 21;
  std::mt19937 rng(seed);
  const auto rig = testing::MakeRig(testing::ServerRigOptions());
  MultiToolEstimator estimator(rig.cameras, Tools(), Raw());
  RunStats stats;
  for (int i = 0; i < 60; ++i) {
    const core::RigidTransform probe = ScriptedProbePose(rig, i * 0.05);
    const std::vector<core::RigidTransform> truth{probe,
                                                  ScopePose(probe * Eigen::Vector3d::Zero(), 0.7)};
    Score(estimator.Estimate(ObserveSet(rig, truth, i * 16'667, 0.5, rng, 20.0)), truth, stats);
  }
  for (int t = 0; t < 2; ++t) {
    EXPECT_GE(stats.visible[t], 55) << Tools()[t].name << " seed " << seed;
    EXPECT_LT(stats.RmsMm(t), 1.0) << Tools()[t].name << " seed " << seed;
  }
  EXPECT_EQ(stats.swapped, 0);
}

// The scope leaves the view: it is reported not seen, with the reason, and
// the probe's poses are those it gets alone.
TEST(MultiToolEstimator, OneToolLeavingLeavesTheOtherUnaffected) {
  const auto rig = testing::MakeRig(testing::ServerRigOptions());
  MultiToolEstimator both(rig.cameras, Tools(), Raw());
  MultiToolEstimator alone(rig.cameras, {Tools()[0]}, Raw());
  std::mt19937 rng(5);
  for (int i = 0; i < 60; ++i) {
    const core::RigidTransform probe = ScriptedProbePose(rig, i * 0.05);
    // In view for the first 20 instants, then 3 m to the side.
    const Eigen::Vector3d offset(i < 20 ? -150 : 3000, 0, 0);
    const std::vector<core::RigidTransform> truth{probe,
                                                  ScopePose(rig.workspace_centre + offset, -0.3)};
    const FrameSet set = ObserveSet(rig, truth, i * 16'667, 0.5, rng, 0.0);
    const auto poses = both.Estimate(set);
    const auto single = alone.Estimate(set);
    if (i < 20) continue;
    ASSERT_EQ(poses.size(), 2u);
    EXPECT_FALSE(poses[1].visible);
    EXPECT_EQ(poses[1].reason, "no camera saw the tool");
    ASSERT_TRUE(poses[0].visible);
    EXPECT_EQ(poses[0].tip, single[0].tip);  // as if the probe were alone
    EXPECT_LT((poses[0].tip - probe * Tools()[0].tip_in_tool).norm(), 2.0);
  }
}

// Each tool has its own filter: two still tools far apart, filtered, each
// settles on its own tip (a shared filter would blend them).
TEST(MultiToolEstimator, EachToolItsOwnFilter) {
  std::mt19937 rng(9);
  const auto rig = testing::MakeRig(testing::ServerRigOptions());
  MultiToolEstimator estimator(rig.cameras, Tools(), PoseEstimatorOptions{});
  const std::vector<core::RigidTransform> truth{
      ScriptedProbePose(rig, 0.0),
      ScopePose(rig.workspace_centre + Eigen::Vector3d(-150, 10, 0), 0.2)};
  std::vector<core::PoseMessage> poses;
  for (int i = 0; i < 60; ++i)
    poses = estimator.Estimate(ObserveSet(rig, truth, i * 16'667, 0.3, rng, 0));
  for (int t = 0; t < 2; ++t) {
    ASSERT_TRUE(poses[t].visible);
    EXPECT_LT((poses[t].tip - truth[t] * Tools()[t].tip_in_tool).norm(), 1.0) << Tools()[t].name;
  }
}

}  // namespace
}  // namespace station::server::tracking
