// Tests of the maximum-likelihood pose against ground truth on the demo rig.
#include "core/reprojection_pose.h"

#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "core/rigid_fit.h"
#include "core/triangulation.h"
#include "tests/support/matchers.h"
#include "tests/support/synthetic_rig.h"

namespace station::core {
namespace {

using station::testing::PoseNear;

// The ideal-pixel views of every probe marker in every camera, with
// Gaussian noise of `noise_px` per axis (the lens is undone exactly);
// `ids`, when given, receives each view's marker id.
std::vector<PoseView> Views(const station::testing::Rig& rig, const RigidTransform& pose,
                            double noise_px, std::mt19937& rng, std::vector<int>* ids = nullptr) {
  std::normal_distribution<double> normal(0.0, noise_px);
  std::vector<PoseView> views;
  for (const Camera& cam : rig.cameras) {
    for (const auto& [id, m] : rig.tool.markers_in_tool) {
      auto px = ProjectWithMatrix(cam.ideal_projection(), pose * m);
      if (!px) continue;
      views.push_back({cam.ideal_projection(), m, *px + Eigen::Vector2d(normal(rng), normal(rng))});
      if (ids) ids->push_back(id);
    }
  }
  return views;
}

// The current estimator's seed: triangulate each marker, rigid fit.
std::optional<RigidTransform> TriangulateAndFit(const ToolDefinition& tool,
                                                const std::vector<PoseView>& views,
                                                const std::vector<int>& ids) {
  std::map<int, std::vector<ViewObservation>> by_marker;
  for (size_t i = 0; i < views.size(); ++i)
    by_marker[ids[i]].push_back({views[i].P, views[i].ideal_px});
  std::map<int, Eigen::Vector3d> points;
  for (const auto& [id, obs] : by_marker) {
    if (auto t = Triangulate(obs)) points[id] = t->point_in_world;
  }
  auto fit = FitTool(tool, points);
  if (!fit) return std::nullopt;
  return fit->world_from_tool;
}

TEST(RefinePoseOnReprojection, ExactWithoutNoiseFromAPerturbedStart) {
  const auto rig = station::testing::MakeRig();
  std::mt19937 rng(1);
  for (int trial = 0; trial < 50; ++trial) {
    STATION_TRIAL_SEED(trial);
    const RigidTransform truth = station::testing::RandomToolPose(rig, rng);
    const auto views = Views(rig, truth, 0.0, rng);
    // 2 deg and 5 mm off: farther than any triangulated seed.
    RigidTransform start = truth;
    start.rotation =
        Eigen::AngleAxisd(2.0 * M_PI / 180, Eigen::Vector3d(1, 2, 3).normalized()) * truth.rotation;
    start.translation += Eigen::Vector3d(3, -4, 0);
    auto r = RefinePoseOnReprojection(views, start);
    ASSERT_TRUE(r.ok()) << r.error().message;
    EXPECT_TRUE(r->converged);
    EXPECT_LT(r->final_rms_px, 1e-6);
    EXPECT_THAT(r->world_from_model, PoseNear(truth, 1e-6, 1e-5));
  }
}

// Issue 13's per-pose question: at 0.5 px on the 2- and 4-camera demo rigs,
// the ML pose's tip RMS against the truth sits at the Cramér-Rao floor
// (within 5%), while triangulate + rigid fit stays above it.
void ExpectTipAtTheFloor(int num_cameras, double max_ratio_to_floor, double min_gain) {
  station::testing::RigOptions options;
  options.num_cameras = num_cameras;
  const auto rig = station::testing::MakeRig(options);
  std::mt19937 rng(7);
  double ss_fit = 0, ss_ml = 0, ss_floor = 0;
  int n = 0;
  for (int trial = 0; trial < 600; ++trial) {
    const RigidTransform truth = station::testing::RandomToolPose(rig, rng);
    std::vector<int> ids;
    const auto views = Views(rig, truth, 0.5, rng, &ids);
    if (views.size() != rig.cameras.size() * rig.tool.markers_in_tool.size()) continue;
    const auto seed = TriangulateAndFit(rig.tool, views, ids);
    ASSERT_TRUE(seed);
    auto ml = RefinePoseOnReprojection(views, *seed);
    ASSERT_TRUE(ml.ok()) << ml.error().message;
    const Eigen::Vector3d tip = truth * rig.tool.tip_in_tool;
    ss_fit += (*seed * rig.tool.tip_in_tool - tip).squaredNorm();
    ss_ml += (ml->world_from_model * rig.tool.tip_in_tool - tip).squaredNorm();
    const double floor = station::testing::TipErrorFloorMm(rig.cameras, rig.tool, truth, 0.5);
    ss_floor += floor * floor;
    ++n;
  }
  ASSERT_GT(n, 300);
  const double fit_mm = std::sqrt(ss_fit / n), ml_mm = std::sqrt(ss_ml / n),
               floor_mm = std::sqrt(ss_floor / n);
  std::printf(
      "%d cameras, %d poses at 0.5 px: tip RMS triangulate+fit %.3f mm, ML %.3f mm, "
      "Cramer-Rao floor %.3f mm\n",
      num_cameras, n, fit_mm, ml_mm, floor_mm);
  EXPECT_LT(ml_mm, max_ratio_to_floor * floor_mm);
  EXPECT_LT(ml_mm, fit_mm * (1.0 - min_gain));
}

TEST(RefinePoseOnReprojection, TwoCameraTipAtTheCramerRaoFloor) {
  ExpectTipAtTheFloor(2, 1.05, 0.05);
}

TEST(RefinePoseOnReprojection, FourCameraTipAtTheCramerRaoFloor) {
  ExpectTipAtTheFloor(4, 1.05, 0.0);
}

// A wrong blob 15 px off the marker's image: the Huber solve bounds its
// pull, then leaves it out; plain least squares is dragged millimetres.
TEST(RefinePoseOnReprojection, OneBadBlobBarelyMovesTheTip) {
  station::testing::RigOptions options;
  options.num_cameras = 4;
  const auto rig = station::testing::MakeRig(options);
  std::mt19937 rng(3);
  double ss_huber = 0, ss_plain = 0;
  int outliers = 0;
  for (int trial = 0; trial < 100; ++trial) {
    const RigidTransform truth = station::testing::RandomToolPose(rig, rng);
    std::vector<int> ids;
    auto views = Views(rig, truth, 0.5, rng, &ids);
    const auto seed = TriangulateAndFit(rig.tool, views, ids);  // before the blob goes bad
    ASSERT_TRUE(seed);
    views[trial % views.size()].ideal_px += Eigen::Vector2d(12.0, -9.0);  // a 15 px wrong blob
    ReprojectionPoseOptions plain;
    plain.huber_px = 0;
    plain.outlier_px = 1e9;  // plain least squares, every view kept
    auto huber = RefinePoseOnReprojection(views, *seed);
    auto ls = RefinePoseOnReprojection(views, *seed, plain);
    ASSERT_TRUE(huber.ok() && ls.ok());
    outliers += huber->outliers;
    EXPECT_FALSE(huber->used[trial % views.size()]);
    const Eigen::Vector3d tip = truth * rig.tool.tip_in_tool;
    ss_huber += (huber->world_from_model * rig.tool.tip_in_tool - tip).squaredNorm();
    ss_plain += (ls->world_from_model * rig.tool.tip_in_tool - tip).squaredNorm();
  }
  const double huber_mm = std::sqrt(ss_huber / 100), plain_mm = std::sqrt(ss_plain / 100);
  std::printf("one 15 px blob of 16 views: tip RMS Huber %.3f mm, least squares %.3f mm\n",
              huber_mm, plain_mm);
  EXPECT_LT(huber_mm, 0.7 * plain_mm);
  EXPECT_LT(huber_mm, 0.55);  // the 4-camera floor at 0.5 px is ~0.49 mm
  EXPECT_LE(outliers, 110);   // the bad blob, and rarely a 4 px noise draw
}

TEST(RefinePoseOnReprojection, CovariancePredictsTheTipScatter) {
  const auto rig = station::testing::MakeRig();
  std::mt19937 rng(11);
  const RigidTransform truth = station::testing::RandomToolPose(rig, rng);
  double ss = 0, predicted = 0;
  const int trials = 400;
  for (int trial = 0; trial < trials; ++trial) {
    const auto views = Views(rig, truth, 0.5, rng);
    auto r = RefinePoseOnReprojection(views, truth);
    ASSERT_TRUE(r.ok());
    ss += (r->world_from_model * rig.tool.tip_in_tool - truth * rig.tool.tip_in_tool).squaredNorm();
    if (trial == 0)
      predicted = PointCovariance(*r, PoseCovariance(*r, 0.5), rig.tool.tip_in_tool).trace();
  }
  // 400 trials: the sample variance is within ~10% of the truth.
  EXPECT_NEAR(std::sqrt(ss / trials), std::sqrt(predicted), 0.12 * std::sqrt(predicted));
}

TEST(RefinePoseOnReprojection, RefusesBadInput) {
  const auto rig = station::testing::MakeRig();
  std::mt19937 rng(5);
  const RigidTransform truth = station::testing::RandomToolPose(rig, rng);
  auto views = Views(rig, truth, 0.0, rng);
  const std::vector<PoseView> two(views.begin(), views.begin() + 2);
  auto r = RefinePoseOnReprojection(two, truth);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error().message.find("at least 3"), std::string::npos) << r.error().message;

  // The tool behind the cameras.
  // The tool mirrored through camera 0's centre: behind it.
  const Eigen::Vector3d centre = rig.cameras[0].CentreInWorld();
  r = RefinePoseOnReprojection(
      views, {truth.rotation, 2.0 * centre - truth.translation -
                                  2.0 * (truth.rotation * Eigen::Vector3d(0, 198.1, 16.553))});
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error().message.find("behind a camera"), std::string::npos) << r.error().message;

  // One camera seeing two markers: the pose is not determined.
  const std::vector<PoseView> one_camera = {views[0], views[1], views[0]};
  r = RefinePoseOnReprojection(one_camera, truth);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error().message.find("undetermined"), std::string::npos) << r.error().message;

  ReprojectionPoseOptions bad;
  bad.max_iterations = 0;
  EXPECT_FALSE(bad.Validate().ok());
  bad = {};
  bad.huber_px = -1;
  EXPECT_FALSE(bad.Validate().ok());
  bad = {};
  bad.outlier_px = 0;
  EXPECT_FALSE(bad.Validate().ok());
  bad = {};
  bad.step_tolerance_mm = 0;
  EXPECT_FALSE(bad.Validate().ok());
  EXPECT_FALSE(RefinePoseOnReprojection(views, truth, bad).ok());
}

}  // namespace
}  // namespace station::core
