// Pivot calibration on the shared synthetic rig: a known tip offset is
// recovered from a noisy recording; too few poses, too little rotation,
// rotation about one axis and unknown cameras are clear errors.
#include "calib/pivot_calibration.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cstdio>
#include <random>

#include "tests/support/matchers.h"
#include "tests/support/synthetic_rig.h"

namespace station::calib {
namespace {

namespace st = station::testing;

// The thesis probe with its tip where a real, hand-assembled one might have
// it: a few mm off the nominal origin of the marker frame.
core::ToolDefinition TrueProbe() {
  core::ToolDefinition tool = core::ThesisProbe();
  tool.tip_in_tool = Eigen::Vector3d(1.8, -2.5, 0.9);
  return tool;
}

class PivotTest : public ::testing::Test {
 protected:
  st::Rig rig_ = st::MakeRig();
  core::Calibration calibration_ = st::RigCalibration(rig_);
  core::ToolDefinition truth_ = TrueProbe();
  core::ToolDefinition nominal_ = core::ThesisProbe();  // tip unknown (origin)
  Eigen::Vector3d pivot_ = rig_.workspace_centre + Eigen::Vector3d(20.0, -30.0, -60.0);
};

TEST_F(PivotTest, RecoversKnownTipOffsetFromNoisyRecording) {
  std::mt19937 rng(11);
  const auto poses = st::PivotToolPoses(truth_, pivot_, 120, 30.0, rng);
  const auto frames = st::RecordTool(rig_, truth_, poses, 0.3, rng);
  PivotOptions options;
  auto fitted = ToolPosesFromRecording(frames, calibration_, nominal_, options);
  ASSERT_TRUE(fitted.ok()) << fitted.error().message;
  EXPECT_GE(fitted->size(), 115u);  // a marker may leave an image
  auto result = SolvePivot(*fitted, options);
  ASSERT_TRUE(result.ok()) << result.error().message;
  EXPECT_LT((result->tip_in_tool - truth_.tip_in_tool).norm(), 0.5)
      << result->tip_in_tool.transpose();
  EXPECT_LT((result->pivot_in_world - pivot_).norm(), 0.5) << result->pivot_in_world.transpose();
  EXPECT_GT(result->rotation_spread_deg, 40.0);
  EXPECT_GE(result->poses_used, 100);
  EXPECT_EQ(result->poses_used + result->poses_rejected, 120);
  // Per-pose residuals are the tip error of one pose: of the order of the
  // Cramér-Rao floor at this noise, well under a millimetre.
  EXPECT_GT(result->rmse_mm, 0.05);
  EXPECT_LT(result->rmse_mm, 1.0);
}

TEST_F(PivotTest, RejectsOutlierPoses) {
  std::mt19937 rng(12);
  auto poses = st::PivotToolPoses(truth_, pivot_, 40, 25.0, rng);
  std::vector<PivotPose> input;
  for (const auto& p : poses) input.push_back({0, p, 0.0, 0.0, false});
  // Three poses where the tip slipped out of the divot by 15 mm.
  for (size_t i : {3u, 17u, 29u}) input[i].world_from_tool.translation += Eigen::Vector3d(15, 0, 0);
  auto result = SolvePivot(input, {});
  ASSERT_TRUE(result.ok()) << result.error().message;
  EXPECT_EQ(result->poses_rejected, 3);
  EXPECT_TRUE(result->poses[3].rejected && result->poses[17].rejected &&
              result->poses[29].rejected);
  EXPECT_LT((result->tip_in_tool - truth_.tip_in_tool).norm(), 1e-6);
  EXPECT_LT(result->rmse_mm, 1e-6);
}

TEST_F(PivotTest, TooFewPosesIsAnError) {
  std::mt19937 rng(13);
  std::vector<PivotPose> input;
  for (const auto& p : st::PivotToolPoses(truth_, pivot_, 9, 30.0, rng))
    input.push_back({0, p, 0, 0, false});
  auto result = SolvePivot(input, {});
  ASSERT_FALSE(result.ok());
  EXPECT_NE(result.error().message.find("at least 10 poses, got 9"), std::string::npos)
      << result.error().message;
}

TEST_F(PivotTest, TooLittleRotationIsAnError) {
  std::mt19937 rng(14);
  std::vector<PivotPose> input;
  for (const auto& p : st::PivotToolPoses(truth_, pivot_, 50, 4.0, rng, 2.0))
    input.push_back({0, p, 0, 0, false});
  auto result = SolvePivot(input, {});
  ASSERT_FALSE(result.ok());
  EXPECT_NE(result.error().message.find("rotates by only"), std::string::npos)
      << result.error().message;
}

TEST_F(PivotTest, RotationAboutOneAxisIsAnError) {
  std::vector<PivotPose> input;
  const Eigen::Matrix3d up =
      Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitX()).toRotationMatrix();
  for (int i = 0; i < 20; ++i) {
    const Eigen::Matrix3d R =
        Eigen::AngleAxisd(-0.4 + 0.04 * i, Eigen::Vector3d::UnitX()).toRotationMatrix() * up;
    input.push_back({0, {R, pivot_ - R * truth_.tip_in_tool}, 0, 0, false});
  }
  auto result = SolvePivot(input, {});
  ASSERT_FALSE(result.ok());
  EXPECT_NE(result.error().message.find("single axis"), std::string::npos)
      << result.error().message;
}

TEST_F(PivotTest, UnknownCameraInRecordingIsAnError) {
  std::mt19937 rng(15);
  auto frames =
      st::RecordTool(rig_, truth_, st::PivotToolPoses(truth_, pivot_, 20, 30.0, rng), 0.3, rng);
  frames[5].camera = "attic";
  auto result = ToolPosesFromRecording(frames, calibration_, nominal_, {});
  ASSERT_FALSE(result.ok());
  EXPECT_NE(result.error().message.find("camera 'attic'"), std::string::npos)
      << result.error().message;
}

TEST_F(PivotTest, SingleCameraRecordingIsAnError) {
  std::mt19937 rng(16);
  auto frames =
      st::RecordTool(rig_, truth_, st::PivotToolPoses(truth_, pivot_, 20, 30.0, rng), 0.3, rng);
  std::erase_if(frames, [&](const core::FrameMessage& f) { return f.camera != "left"; });
  auto result = ToolPosesFromRecording(frames, calibration_, nominal_, {});
  ASSERT_FALSE(result.ok());
  EXPECT_NE(result.error().message.find("at least 2"), std::string::npos) << result.error().message;
}

// Isotropic noise on the true markers, fitted: the mean tip error over
// trials is the estimator's bias (the plain least squares pulls the tip
// towards the markers, errors-in-variables; the thesis probe's markers sit
// ~200 mm from its tip). Without rotation_cov the solve is the plain one.
Eigen::Vector3d MeanTipError(const core::ToolDefinition& truth, const Eigen::Vector3d& pivot,
                             double sigma_mm, bool with_uncertainty) {
  std::mt19937 rng(21);
  const int trials = 100;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (int trial = 0; trial < trials; ++trial) {
    std::normal_distribution<double> normal(0.0, sigma_mm);
    std::vector<PivotPose> input;
    for (const auto& T : st::PivotToolPoses(truth, pivot, 200, 25.0, rng)) {
      std::map<int, Eigen::Vector3d> markers;
      for (const auto& [id, m] : truth.markers_in_tool)
        markers[id] = T * m + Eigen::Vector3d(normal(rng), normal(rng), normal(rng));
      auto fit = core::FitTool(truth, markers);
      if (!fit) continue;
      PivotPose pose;
      pose.world_from_tool = fit->world_from_tool;
      if (with_uncertainty) SetPoseUncertainty(truth, fit->markers_used, fit->rms_mm, pose);
      input.push_back(pose);
    }
    auto result = SolvePivot(input, {});
    EXPECT_TRUE(result.ok()) << result.error().message;
    if (result.ok()) mean += (result->tip_in_tool - truth.tip_in_tool) / trials;
  }
  return mean;
}

TEST_F(PivotTest, CorrectsTheErrorsInVariablesBiasOfNoisyRotations) {
  // 0.5 mm per marker: about the triangulation noise of 0.5 px on the demo rig.
  const Eigen::Vector3d plain = MeanTipError(truth_, pivot_, 0.5, false);
  const Eigen::Vector3d corrected = MeanTipError(truth_, pivot_, 0.5, true);
  std::printf(
      "pivot tip bias at 0.5 mm: plain (%.3f, %.3f, %.3f), corrected (%.3f, %.3f, %.3f) mm\n",
      plain.x(), plain.y(), plain.z(), corrected.x(), corrected.y(), corrected.z());
  // The bias the correction is for, mostly along the shaft (+y, towards the
  // markers); the mean over 100 trials scatters by ~0.015 mm.
  EXPECT_GT(plain.norm(), 0.1) << plain.transpose();
  EXPECT_LT(corrected.norm(), 0.05)
      << corrected.transpose() << " (plain " << plain.transpose() << ")";
}

// Issue 13's pivot at 0.5 px on the demo rig, as a technician does it (a
// 30 deg cone, ~200 poses over a 15 s pivot at 15 fps): the tip from the
// maximum-likelihood poses against the tip from the rigid fits, over 12
// recordings, against the truth. Both are ~0.15 mm off (the mean of 200
// poses; the errors-in-variables correction keeps either unbiased): the ML
// poses' lower per-pose noise barely moves the tip.
TEST_F(PivotTest, MaximumLikelihoodPosesKeepTheTipWithinAFewTenths) {
  double ss_ml = 0, ss_fit = 0;
  Eigen::Vector3d mean_ml = Eigen::Vector3d::Zero(), mean_fit = Eigen::Vector3d::Zero();
  const int recordings = 12;
  for (int r = 0; r < recordings; ++r) {
    STATION_TRIAL_SEED(r);
    std::mt19937 rng(100 + r);
    const auto frames =
        st::RecordTool(rig_, truth_, st::PivotToolPoses(truth_, pivot_, 200, 30.0, rng), 0.5, rng);
    for (bool ml : {true, false}) {
      PivotOptions options;
      options.refine_on_reprojection = ml;
      auto fitted = ToolPosesFromRecording(frames, calibration_, nominal_, options);
      ASSERT_TRUE(fitted.ok()) << fitted.error().message;
      auto result = SolvePivot(*fitted, options);
      ASSERT_TRUE(result.ok()) << result.error().message;
      const Eigen::Vector3d e = result->tip_in_tool - truth_.tip_in_tool;
      (ml ? ss_ml : ss_fit) += e.squaredNorm();
      (ml ? mean_ml : mean_fit) += e / recordings;
    }
  }
  const double ml_mm = std::sqrt(ss_ml / recordings), fit_mm = std::sqrt(ss_fit / recordings);
  std::printf(
      "pivot tip at 0.5 px, %d recordings: RMS ML poses %.3f mm (mean %.3f, %.3f, %.3f), "
      "rigid fits %.3f mm (mean %.3f, %.3f, %.3f)\n",
      recordings, ml_mm, mean_ml.x(), mean_ml.y(), mean_ml.z(), fit_mm, mean_fit.x(), mean_fit.y(),
      mean_fit.z());
  EXPECT_LT(ml_mm, 1.1 * fit_mm);
  EXPECT_LT(ml_mm, 0.25);
  EXPECT_LT(mean_ml.norm(), 0.1);  // the 12 recordings' mean: no bias left
}

TEST_F(PivotTest, UncertaintyOfAnExactFitIsZero) {
  PivotPose pose;
  SetPoseUncertainty(truth_, {1, 2, 3, 4}, 0.0, pose);
  EXPECT_LT(pose.rotation_cov.norm(), 1e-15);
  EXPECT_NEAR(pose.centroid_in_tool.y(), (126.617 + 177.277 + 226.424 + 262.097) / 4, 1e-2);
  SetPoseUncertainty(truth_, {1, 2}, 0.5, pose);  // too few markers: no correction
  EXPECT_LT(pose.rotation_cov.norm() + pose.centroid_in_tool.norm(), 1e-15);
}

TEST(RotationSpread, IsTheLargestPairwiseAngle) {
  const core::RigidTransform a,
      b{Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitX()).toRotationMatrix(),
        Eigen::Vector3d::Zero()},
      c{Eigen::AngleAxisd(-0.2, Eigen::Vector3d::UnitX()).toRotationMatrix(),
        Eigen::Vector3d::Zero()};
  EXPECT_NEAR(RotationSpreadDeg({&a, &b, &c}), 0.5 * 180.0 / M_PI, 1e-9);
}

}  // namespace
}  // namespace station::calib
