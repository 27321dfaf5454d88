// Tests of the frame calibration: seeded simulations on the synthetic rig
// and every rejected input.
#include "calib/frame_calibration.h"

#include <gtest/gtest.h>

#include <random>

#include "core/triangulation.h"
#include "tests/support/synthetic_rig.h"

namespace station::calib {
namespace {

using testing::CalibRigCameras;
using testing::ObservationsOf;
using testing::ThesisFrame;

core::CameraIntrinsicsFile IntrinsicsOf(const core::Camera& cam) {
  return {cam.name(), cam.intrinsics(), 0.2};
}

TEST(CalibrateFromFrame, DltWithoutNoiseOrDistortionIsExact) {
  core::Intrinsics pinhole = testing::CalibRigIntrinsics();
  pinhole.distortion = {};
  testing::RigOptions options = testing::CalibRigOptions(2);
  options.intrinsics = pinhole;
  const auto rig = testing::MakeRig(options).cameras;
  std::mt19937 rng(1);
  std::vector<core::PointObservations> obs;
  for (const auto& cam : rig) obs.push_back(ObservationsOf(cam, ThesisFrame(), 0.0, rng));
  auto result = CalibrateFromFrame(ThesisFrame(), obs, {});
  ASSERT_TRUE(result.ok()) << result.error().message;
  EXPECT_FALSE(result->used_intrinsics);
  ASSERT_EQ(result->calibration.cameras.size(), 2u);
  EXPECT_FALSE(result->calibration.cameras[0].has_model());
  EXPECT_LT(result->cameras[0].rms_px, 1e-6);
  EXPECT_EQ(result->point_errors.size(), 12u);
  EXPECT_LT(result->reconstruction_rms_mm, 1e-6);
  for (size_t c = 0; c < rig.size(); ++c) {
    EXPECT_LT((result->calibration.cameras[c].CentreInWorld() - rig[c].CentreInWorld()).norm(),
              1e-4);
  }
}

// Mean 3D error of points spread over the 50 cm workspace, triangulated
// from exact (noise-free) raw pixels with `calibration`: the error is then
// the calibration's alone, and includes the image edges the frame missed.
double WorkspaceErrorMm(const core::Calibration& calibration,
                        const std::vector<core::Camera>& truth) {
  std::mt19937 rng(42);
  std::uniform_real_distribution<double> u(-250.0, 250.0);
  double sum = 0;
  int n = 0;
  for (int i = 0; i < 300; ++i) {
    const Eigen::Vector3d x = testing::WorkspaceCentre() + Eigen::Vector3d(u(rng), u(rng), u(rng));
    std::vector<core::ViewObservation> views;
    for (size_t c = 0; c < truth.size(); ++c) {
      auto px = truth[c].Project(x);
      if (!px || !truth[c].Contains(*px)) break;
      auto ideal = calibration.cameras[c].Undistort(*px);
      if (!ideal.ok()) break;
      views.push_back({calibration.cameras[c].ideal_projection(), *ideal});
    }
    if (views.size() != truth.size()) continue;
    auto tri = core::Triangulate(views);
    if (!tri) continue;
    sum += (tri->point_in_world - x).norm();
    ++n;
  }
  EXPECT_GT(n, 100);
  return sum / std::max(n, 1);
}

// Seeded trials: with known intrinsics and 0.3 px noise the pose is found
// within a few mm / tenths of a degree from 12 points, the reprojection RMS
// is at the noise level, and over the workspace the result is far better than
// the DLT's (no lens model) from the same observations.
TEST(CalibrateFromFrame, IntrinsicsRecoverPosesAndBeatDlt) {
  const auto rig = CalibRigCameras(2);
  double dlt_sum = 0, model_sum = 0;
  constexpr int kTrials = 10;
  for (int trial = 0; trial < kTrials; ++trial) {
    SCOPED_TRACE("seed " + std::to_string(trial));
    std::mt19937 rng(static_cast<unsigned>(100 + trial));
    std::vector<core::PointObservations> obs;
    std::vector<core::CameraIntrinsicsFile> intr;
    for (const auto& cam : rig) {
      obs.push_back(ObservationsOf(cam, ThesisFrame(), 0.3, rng));
      ASSERT_EQ(obs.back().points.size(), 12u);
      intr.push_back(IntrinsicsOf(cam));
    }
    auto model = CalibrateFromFrame(ThesisFrame(), obs, intr);
    ASSERT_TRUE(model.ok()) << model.error().message;
    auto dlt = CalibrateFromFrame(ThesisFrame(), obs, {});
    ASSERT_TRUE(dlt.ok()) << dlt.error().message;
    for (size_t c = 0; c < rig.size(); ++c) {
      const core::Camera& got = model->calibration.cameras[c];
      ASSERT_TRUE(got.has_model());
      EXPECT_LT((got.CentreInWorld() - rig[c].CentreInWorld()).norm(), 15.0);
      EXPECT_LT(core::RotationAngleDeg(got.camera_from_world().rotation,
                                       rig[c].camera_from_world().rotation),
                0.5);
      EXPECT_LT(model->cameras[c].rms_px, 0.6);
      EXPECT_GT(model->cameras[c].refinement.iterations, 0);
    }
    EXPECT_LT(model->reconstruction_rms_mm, 0.5);
    model_sum += WorkspaceErrorMm(model->calibration, rig);
    dlt_sum += WorkspaceErrorMm(dlt->calibration, rig);
  }
  EXPECT_LT(model_sum, 0.5 * dlt_sum) << "workspace error: intrinsics " << model_sum / kTrials
                                      << " mm vs DLT " << dlt_sum / kTrials << " mm";
}

class FrameBadInput : public ::testing::Test {
 protected:
  void SetUp() override {
    rig_ = CalibRigCameras(2);
    std::mt19937 rng(7);
    for (const auto& cam : rig_) {
      obs_.push_back(ObservationsOf(cam, ThesisFrame(), 0.1, rng));
      intr_.push_back(IntrinsicsOf(cam));
    }
  }
  std::string ErrorOf(const core::PointSet& frame) {
    auto r = CalibrateFromFrame(frame, obs_, intr_);
    return r.ok() ? "" : r.error().message;
  }
  std::vector<core::Camera> rig_;
  std::vector<core::PointObservations> obs_;
  std::vector<core::CameraIntrinsicsFile> intr_;
};

TEST_F(FrameBadInput, TooFewPointsForACamera) {
  for (int id = 1; id <= 7; ++id) obs_[1].points.erase(id);
  EXPECT_NE(ErrorOf(ThesisFrame()).find("camera 'cam1': 5 frame points observed, at least 6"),
            std::string::npos)
      << ErrorOf(ThesisFrame());
  auto dlt = CalibrateFromFrame(ThesisFrame(), obs_, {});
  ASSERT_FALSE(dlt.ok());
}

TEST_F(FrameBadInput, CoplanarFrame) {
  core::PointSet flat = ThesisFrame();
  for (auto& [id, p] : flat.points) p.z() = 0.0;
  EXPECT_NE(ErrorOf(flat).find("coplanar"), std::string::npos) << ErrorOf(flat);
}

TEST_F(FrameBadInput, CoplanarSubsetSeenByACamera) {
  // Points 1-3 and 10-12 lie in two lines: together they span only a plane.
  for (int id : {4, 5, 6, 7, 8, 9}) obs_[0].points.erase(id);
  core::PointSet frame = ThesisFrame();
  for (int id : {1, 2, 3}) frame.points[id] = Eigen::Vector3d(100.0 * id, 0, 0);
  for (int id : {10, 11, 12}) frame.points[id] = Eigen::Vector3d(100.0 * (id - 9), 50, 0);
  EXPECT_NE(ErrorOf(frame).find("coplanar"), std::string::npos) << ErrorOf(frame);
}

TEST_F(FrameBadInput, UnknownPointId) {
  obs_[0].points[99] = Eigen::Vector2d(10, 10);
  EXPECT_NE(ErrorOf(ThesisFrame()).find("point id 99 is not in the calibration frame"),
            std::string::npos);
}

TEST_F(FrameBadInput, IntrinsicsForAnotherCamera) {
  intr_[1].name = "other";
  EXPECT_NE(ErrorOf(ThesisFrame()).find("'other' match no observation file"), std::string::npos)
      << ErrorOf(ThesisFrame());
}

TEST_F(FrameBadInput, ImageSizeDisagrees) {
  intr_[0].intrinsics.width = 1280;
  EXPECT_NE(
      ErrorOf(ThesisFrame()).find("observations are 1920x1080 but its intrinsics are 1280x1080"),
      std::string::npos);
}

TEST_F(FrameBadInput, SameCameraTwice) {
  obs_[1].camera = obs_[0].camera;
  EXPECT_NE(ErrorOf(ThesisFrame()).find("observed twice"), std::string::npos);
}

TEST(FrameCalibrationOptions, Validate) {
  FrameCalibrationOptions o;
  EXPECT_TRUE(o.Validate().ok());
  o.huber_px = 0;
  EXPECT_FALSE(o.Validate().ok());
  o = {};
  o.max_iterations = 0;
  EXPECT_FALSE(o.Validate().ok());
}

}  // namespace
}  // namespace station::calib
