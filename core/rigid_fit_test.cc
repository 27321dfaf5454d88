// Tests of the rigid fit and tool pose estimation.
#include "core/rigid_fit.h"

#include <gtest/gtest.h>

#include <random>

#include "tests/support/matchers.h"
#include "tests/support/synthetic_rig.h"

namespace station::core {
namespace {

using station::testing::EigenNear;
using station::testing::PoseNear;

RigidTransform RandomTransform(std::mt19937& rng) {
  std::normal_distribution<double> n(0, 1);
  std::uniform_real_distribution<double> u(-500, 500);
  return RigidTransform::FromQuaternion(Eigen::Quaterniond(n(rng), n(rng), n(rng), n(rng)),
                                        Eigen::Vector3d(u(rng), u(rng), u(rng)));
}

TEST(FitRigidTransform, ExactForRandomTransforms) {
  const ToolDefinition probe = ThesisProbe();
  std::vector<Eigen::Vector3d> from;
  for (const auto& [id, p] : probe.markers_in_tool) from.push_back(p);
  for (int seed = 0; seed < 200; ++seed) {
    STATION_TRIAL_SEED(seed);
    std::mt19937 rng(seed);
    const RigidTransform T = RandomTransform(rng);
    std::vector<Eigen::Vector3d> to;
    for (const auto& p : from) to.push_back(T * p);
    auto fit = FitRigidTransform(from, to);
    ASSERT_TRUE(fit.ok());
    EXPECT_THAT(*fit, PoseNear(T, 1e-8, 1e-8));
  }
}

TEST(FitTool, TipErrorWithNoiseMatchesPropagation) {
  // 0.3 mm isotropic marker noise on the probe: the tip, ~200 mm from the
  // markers' centroid, sees the rotation error amplified. Compare the RMS
  // over many trials with a Monte-Carlo-free bound: it must stay below 3 mm
  // and above the translation-only floor sigma*sqrt(3/N).
  const ToolDefinition probe = ThesisProbe();
  std::mt19937 rng(11);
  std::normal_distribution<double> noise(0, 0.3);
  double sum2 = 0;
  const int trials = 2000;
  for (int i = 0; i < trials; ++i) {
    const RigidTransform T = RandomTransform(rng);
    std::map<int, Eigen::Vector3d> seen;
    for (const auto& [id, p] : probe.markers_in_tool)
      seen[id] = T * p + Eigen::Vector3d(noise(rng), noise(rng), noise(rng));
    auto pose = FitTool(probe, seen);
    ASSERT_TRUE(pose.has_value());
    sum2 += (pose->tip_in_world - T * probe.tip_in_tool).squaredNorm();
  }
  const double rms = std::sqrt(sum2 / trials);
  EXPECT_GT(rms, 0.3 * std::sqrt(3.0 / 4.0));
  EXPECT_LT(rms, 3.0);
}

TEST(FitTool, RejectsOneBadMarker) {
  const ToolDefinition probe = ThesisProbe();
  std::mt19937 rng(5);
  for (int bad = 1; bad <= 4; ++bad) {
    const RigidTransform T = RandomTransform(rng);
    std::map<int, Eigen::Vector3d> seen;
    for (const auto& [id, p] : probe.markers_in_tool) seen[id] = T * p;
    seen[bad] += Eigen::Vector3d(8, -5, 3);
    auto pose = FitTool(probe, seen);
    ASSERT_TRUE(pose.has_value());
    ASSERT_TRUE(pose->rejected_marker.has_value());
    EXPECT_EQ(*pose->rejected_marker, bad);
    EXPECT_THAT(pose->tip_in_world, EigenNear(T.translation, 1e-6));
    EXPECT_EQ(pose->markers_used.size(), 3u);
  }
}

TEST(FitTool, NothingForTooFewMarkersOrBadFit) {
  const ToolDefinition probe = ThesisProbe();
  std::map<int, Eigen::Vector3d> two = {{1, probe.markers_in_tool.at(1)},
                                        {2, probe.markers_in_tool.at(2)}};
  EXPECT_FALSE(FitTool(probe, two).has_value());
  // Unknown ids do not count.
  two[9] = Eigen::Vector3d(1, 2, 3);
  EXPECT_FALSE(FitTool(probe, two).has_value());
  // Three markers distorted beyond the RMS gate.
  std::map<int, Eigen::Vector3d> bad = {
      {1, probe.markers_in_tool.at(1)},
      {2, probe.markers_in_tool.at(2) + Eigen::Vector3d(0, 20, 0)},
      {3, probe.markers_in_tool.at(3)}};
  EXPECT_FALSE(FitTool(probe, bad).has_value());
}

TEST(FitRigidTransform, RejectsDegenerateInput) {
  EXPECT_FALSE(FitRigidTransform({{0, 0, 0}, {1, 0, 0}}, {{0, 0, 0}, {1, 0, 0}}).ok());
  EXPECT_FALSE(
      FitRigidTransform({{0, 0, 0}, {1, 0, 0}, {2, 0, 0}}, {{0, 0, 0}, {1, 0, 0}, {2, 0, 0}}).ok());
  EXPECT_FALSE(FitRigidTransform({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}}, {{0, 0, 0}, {1, 0, 0}}).ok());
}

}  // namespace
}  // namespace station::core
