// Tests of the pose estimator on synthetic cameras against ground truth:
// accuracy, outlier views, invisible tools and their reasons, blobs sharing
// an id, per-camera residuals, the filter, options validation.
#include "server/tracking/pose_estimator.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <random>
#include <stdexcept>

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

// Issue 13's per-pose floor: on the demo rig at 0.5 px the estimator's raw
// tip (the maximum-likelihood pose) is at the Cramer-Rao floor of each pose
// (within 5% over 400 random poses), below triangulate + rigid fit (~10%
// above the floor with 2 cameras).
TEST(PoseEstimator, RawTipIsAtTheCramerRaoFloor) {
  const auto rig = testing::MakeRig();  // data/demo/calibration.json's geometry
  PoseEstimator estimator(rig.cameras, rig.tool, Raw());
  std::mt19937 rng(17);
  double ss = 0, ss_floor = 0, ss_fit = 0;
  int n = 0;
  for (int i = 0; i < 400; ++i) {
    const auto truth = testing::RandomToolPose(rig, rng);
    const auto set = Observe(rig, truth, i * 10000, 0.5, rng);
    if (std::any_of(set.frames.begin(), set.frames.end(),
                    [](const TimedFrame& f) { return f.frame.markers.size() != 4; }))
      continue;
    EstimateDetails details;
    const auto pose = estimator.Estimate(set, &details);
    ASSERT_TRUE(pose.visible) << pose.reason;
    const Eigen::Vector3d tip = truth * rig.tool.tip_in_tool;
    ss += (pose.tip - tip).squaredNorm();
    std::map<int, Eigen::Vector3d> markers;
    for (size_t k = 0; k < pose.markers.size(); ++k) markers[pose.marker_ids[k]] = pose.markers[k];
    ss_fit += (core::FitTool(rig.tool, markers)->tip_in_world - tip).squaredNorm();
    const double floor = testing::TipErrorFloorMm(rig.cameras, rig.tool, truth, 0.5);
    ss_floor += floor * floor;
    ++n;
  }
  ASSERT_GT(n, 250);
  const double rms = std::sqrt(ss / n), floor = std::sqrt(ss_floor / n),
               fit = std::sqrt(ss_fit / n);
  std::printf("%d poses at 0.5 px: raw tip RMS %.3f mm, triangulate + fit %.3f mm, floor %.3f mm\n",
              n, rms, fit, floor);
  EXPECT_LT(rms, 1.05 * floor);
  EXPECT_LT(rms, fit);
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

// Drops marker `id` from camera frame `c` of `set`.
void Drop(FrameSet& set, size_t c, int id) {
  auto& markers = set.frames[c].frame.markers;
  markers.erase(std::remove_if(markers.begin(), markers.end(),
                               [&](const core::MarkerObservation& m) { return m.id == id; }),
                markers.end());
}

core::MarkerObservation& Blob(FrameSet& set, size_t c, int id) {
  for (auto& m : set.frames[c].frame.markers)
    if (m.id == id) return m;
  throw std::runtime_error("no blob");
}

TEST(PoseEstimator, SaysWhyAPoseIsNotVisible) {
  const auto rig = testing::MakeRig(testing::ServerRigOptions());
  std::mt19937 rng(3);
  PoseEstimator estimator(rig.cameras, rig.tool, Raw());
  const auto truth = ScriptedProbePose(rig, 0.0);

  auto pose = estimator.Estimate(FrameSet{});
  EXPECT_FALSE(pose.visible);
  EXPECT_EQ(pose.reason, "no camera saw the tool");
  EXPECT_EQ(pose.markers_seen, (std::map<std::string, int>{{"left", 0}, {"right", 0}}));

  FrameSet one = Observe(rig, truth, 0, 0.0, rng);
  one.frames.back().frame.markers.clear();
  pose = estimator.Estimate(one);
  EXPECT_EQ(pose.reason, "only camera left saw the tool");
  EXPECT_EQ(pose.markers_seen, (std::map<std::string, int>{{"left", 4}, {"right", 0}}));

  // The right camera's frame missed the instant (late on a loaded agent):
  // the reason says so rather than that right did not see the tool.
  FrameSet late = Observe(rig, truth, 0, 0.0, rng);
  late.frames.pop_back();
  pose = estimator.Estimate(late);
  EXPECT_EQ(pose.reason, "no frame from camera right for this instant");
  EXPECT_EQ(pose.markers_seen, (std::map<std::string, int>{{"left", 4}, {"right", 0}}));

  FrameSet few = Observe(rig, truth, 0, 0.0, rng);
  for (auto& f : few.frames) f.frame.markers.resize(2);
  EXPECT_EQ(estimator.Estimate(few).reason, "only 2 markers triangulated (3 needed)");

  FrameSet half = Observe(rig, truth, 0, 0.0, rng);
  Drop(half, 1, 3);
  Drop(half, 1, 4);
  pose = estimator.Estimate(half);
  EXPECT_EQ(pose.reason, "markers 3, 4 seen by one camera only");
  EXPECT_EQ(pose.markers_seen, (std::map<std::string, int>{{"left", 4}, {"right", 2}}));

  // A blob 40 px off its epipolar line, with only 3 markers in view.
  FrameSet off = Observe(rig, truth, 0, 0.0, rng);
  for (size_t c = 0; c < 2; ++c) Drop(off, c, 4);
  Blob(off, 1, 2).v += 40.0;
  pose = estimator.Estimate(off);
  EXPECT_FALSE(pose.visible);
  EXPECT_EQ(pose.reason.rfind("marker 2 reprojection ", 0), 0u) << pose.reason;
  EXPECT_NE(pose.reason.find("px over the 3.0 px gate"), std::string::npos) << pose.reason;
  EXPECT_TRUE(estimator.Estimate(Observe(rig, truth, 0, 0.0, rng)).reason.empty());
}

TEST(PoseEstimator, FitGateReasonNamesTheRms) {
  const auto rig = testing::MakeRig(testing::ServerRigOptions());
  std::mt19937 rng(3);
  testing::Rig bent_rig = rig;
  bent_rig.tool.markers_in_tool[2] += Eigen::Vector3d(0, 0, 12.0);
  FrameSet set = Observe(bent_rig, ScriptedProbePose(rig, 0.0), 0, 0.0, rng);
  for (size_t c = 0; c < 2; ++c) Drop(set, c, 4);
  PoseEstimatorOptions o = Raw();
  o.fit.max_rms_mm = 1.0;
  PoseEstimator estimator(rig.cameras, rig.tool, o);
  const auto pose = estimator.Estimate(set);
  ASSERT_FALSE(pose.visible);
  // 12 mm out of line over 3 markers: an RMS of a few millimetres.
  EXPECT_EQ(pose.reason.rfind("fit RMS ", 0), 0u) << pose.reason;
  EXPECT_NE(pose.reason.find(" mm over the 1.0 mm gate"), std::string::npos) << pose.reason;
}

TEST(PoseEstimator, ReportsPerCameraResiduals) {
  const auto rig = testing::MakeRig(testing::ServerRigOptions(3));
  std::mt19937 rng(8);
  PoseEstimator estimator(rig.cameras, rig.tool, Raw());
  const auto truth = ScriptedProbePose(rig, 1.5);
  EstimateDetails exact;
  ASSERT_TRUE(estimator.Estimate(Observe(rig, truth, 0, 0.0, rng), &exact).visible);
  ASSERT_EQ(exact.camera_residuals.size(), 3u);
  for (const auto& r : exact.camera_residuals) {
    EXPECT_EQ(r.views, 4);
    EXPECT_LT(r.rms_px, 1e-3);
  }
  ASSERT_TRUE(exact.world_from_tool.has_value());
  EXPECT_LT((exact.world_from_tool->translation - truth.translation).norm(), 1e-3);
  // One camera's blobs all 12 px off (a bumped camera): its views are
  // outliers for triangulation but its residual shows the offset.
  FrameSet set = Observe(rig, truth, 0, 0.0, rng);
  for (auto& m : set.frames[2].frame.markers) m.u += 12.0;
  EstimateDetails bumped;
  ASSERT_TRUE(estimator.Estimate(set, &bumped).visible);
  EXPECT_NEAR(bumped.camera_residuals[2].rms_px, 12.0, 1.0);
  EXPECT_LT(bumped.camera_residuals[0].rms_px, 1.0);
}

TEST(PoseEstimator, ChoosesAmongBlobsSharingAnId) {
  const unsigned seed = 21;
  std::mt19937 rng(seed);
  const auto rig = testing::MakeRig(testing::ServerRigOptions());
  PoseEstimator estimator(rig.cameras, rig.tool, Raw());
  for (int i = 0; i < 20; ++i) {
    const auto truth = ScriptedProbePose(rig, i * 0.37);
    const Eigen::Vector3d tip = truth * rig.tool.tip_in_tool;
    // A decoy of marker 2's colour in the right camera, off the epipolar
    // line, with a better quality than the real blob.
    FrameSet set = Observe(rig, truth, i, 0.3, rng);
    core::MarkerObservation decoy = Blob(set, 1, 2);
    Blob(set, 1, 2).quality = 0.6;
    decoy.u += 70.0;
    decoy.v -= 55.0;
    decoy.quality = 0.9;
    set.frames[1].frame.markers.push_back(decoy);
    EstimateDetails details;
    auto pose = estimator.Estimate(set, &details);
    ASSERT_TRUE(pose.visible) << pose.reason << " seed " << seed;
    EXPECT_EQ(details.ambiguous_ids, 1);
    EXPECT_EQ(pose.marker_ids.size(), 4u);
    EXPECT_LT((pose.tip - tip).norm(), 1.5) << "seed " << seed;

    // A decoy ON the epipolar line: the left camera's ray of marker 2 40 mm
    // deeper, seen by the right camera. It triangulates perfectly; only the
    // tool's marker distances tell it apart.
    FrameSet line = Observe(rig, truth, i, 0.3, rng);
    const Eigen::Vector3d m2 = truth * rig.tool.markers_in_tool.at(2);
    const Eigen::Vector3d left_centre = rig.cameras[0].CentreInWorld();
    const Eigen::Vector3d deeper = m2 + 40.0 * (m2 - left_centre).normalized();
    const auto px = rig.cameras[1].Project(deeper);
    ASSERT_TRUE(px.has_value());
    line.frames[1].frame.markers.push_back({2, px->x(), px->y(), 300.0, 0.95});
    pose = estimator.Estimate(line, &details);
    ASSERT_TRUE(pose.visible) << pose.reason;
    EXPECT_EQ(pose.marker_ids.size(), 4u);
    EXPECT_FALSE(details.rejected_marker.has_value());
    EXPECT_LT((pose.tip - tip).norm(), 1.5) << "seed " << seed;
  }
}

TEST(PoseEstimator, DuplicateIdsInEveryCameraStayBounded) {
  // A second tool of the same colours (another shape) beside the probe:
  // every id twice in each of three cameras; the probe must come from its
  // own blobs.
  const auto rig = testing::MakeRig(testing::ServerRigOptions(3));
  testing::Rig other_rig = rig;
  for (auto& [id, p] : other_rig.tool.markers_in_tool)
    p = Eigen::Vector3d(1.3 * p.x(), 0.8 * p.y(), p.z());
  std::mt19937 rng(4);
  const auto truth = ScriptedProbePose(rig, 0.8);
  core::RigidTransform other = truth;
  other.translation += Eigen::Vector3d(90.0, 40.0, -30.0);
  FrameSet set = Observe(rig, truth, 0, 0.3, rng);
  for (size_t c = 0; c < 3; ++c) {
    const auto more = testing::ObserveFrame(other_rig, c, other, 0, 0, 0.3, rng);
    for (const auto& m : more.markers) set.frames[c].frame.markers.push_back(m);
  }
  PoseEstimator estimator(rig.cameras, rig.tool, Raw());
  EstimateDetails details;
  const auto pose = estimator.Estimate(set, &details);
  ASSERT_TRUE(pose.visible) << pose.reason;
  EXPECT_EQ(details.ambiguous_ids, 4);
  EXPECT_EQ(pose.markers_seen.at("cam0"), 4);
  EXPECT_LT((pose.tip - truth * rig.tool.tip_in_tool).norm(), 1.0);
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

// The default tip filter follows a tool moving at 150 mm/s (a quick hand
// motion, at 120 Hz) within 0.6 mm, the 2-camera tip target: the One-Euro lag settles at
// v / (2 pi (f_min + beta v)), 2.8 mm with beta 0.05 per mm/s, 0.5 mm with 0.3.
TEST(PoseEstimator, DefaultFilterFollowsAMovingToolWithinTheTipTarget) {
  std::mt19937 rng(5);
  const auto rig = testing::MakeRig(testing::ServerRigOptions());
  PoseEstimator filtered(rig.cameras, rig.tool, PoseEstimatorOptions{});
  const auto start = ScriptedProbePose(rig, 2.0);
  const Eigen::Vector3d velocity_mm_s(150.0, 0.0, 0.0);
  double worst_mm = 0;
  for (int i = 0; i < 120; ++i) {
    core::RigidTransform pose = start;
    pose.translation += velocity_mm_s * (i / 120.0 - 0.5);  // 150 mm through the start
    const auto set = Observe(rig, pose, 1'765'000'000'000'000 + i * 8333, 0.0, rng);
    const auto p = filtered.Estimate(set);
    ASSERT_TRUE(p.visible) << i;
    if (i >= 60) worst_mm = std::max(worst_mm, (p.tip - pose * rig.tool.tip_in_tool).norm());
  }
  EXPECT_LT(worst_mm, 0.6);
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
  o = {};
  o.refinement.huber_px = -1;
  EXPECT_FALSE(o.Validate().ok());
}

}  // namespace
}  // namespace station::server::tracking
