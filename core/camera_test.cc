// Tests of the camera model: projection, distortion round trips, DLT cameras.
#include "core/camera.h"

#include <gtest/gtest.h>

#include <random>

#include "core/dlt.h"
#include "tests/support/matchers.h"
#include "tests/support/synthetic_rig.h"

namespace station::core {
namespace {

using station::testing::EigenNear;

Intrinsics PiIntrinsics() {
  Intrinsics in;
  in.width = 1920;
  in.height = 1080;
  in.K << 1450, 0, 962, 0, 1452, 537, 0, 0, 1;
  in.distortion = station::testing::PiCameraV2Distortion();
  return in;
}

TEST(Intrinsics, DistortUndistortRoundTripOverTheWholeImage) {
  const Intrinsics in = PiIntrinsics();
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> u(0, 1919), v(0, 1079);
  for (int trial = 0; trial < 2000; ++trial) {
    STATION_TRIAL_SEED(trial);
    const Eigen::Vector2d raw(u(rng), v(rng));
    auto n = in.UndistortToNormalised(raw);
    ASSERT_TRUE(n.ok()) << n.error().message;
    auto back = in.ProjectFromCamera(Eigen::Vector3d(n->x(), n->y(), 1.0));
    ASSERT_TRUE(back.has_value());
    EXPECT_THAT(*back, EigenNear(raw, 1e-6));
  }
}

TEST(Intrinsics, UndistortMatchesKnownPoint) {
  Intrinsics in = PiIntrinsics();
  // A normalised point distorted by hand with OpenCV's formula.
  const Eigen::Vector2d n(0.3, -0.2);
  const double r2 = 0.13;
  const Distortion& d = in.distortion;
  const double radial = 1 + d.k1 * r2 + d.k2 * r2 * r2 + d.k3 * r2 * r2 * r2;
  const double xd = 0.3 * radial + 2 * d.p1 * 0.3 * -0.2 + d.p2 * (r2 + 2 * 0.09);
  const double yd = -0.2 * radial + d.p1 * (r2 + 2 * 0.04) + 2 * d.p2 * 0.3 * -0.2;
  const Eigen::Vector2d raw(1450 * xd + 962, 1452 * yd + 537);
  auto ideal = in.UndistortPixel(raw);
  ASSERT_TRUE(ideal.ok());
  EXPECT_THAT(*ideal, EigenNear(Eigen::Vector2d(1450 * 0.3 + 962, 1452 * -0.2 + 537), 1e-6));
}

TEST(Intrinsics, UndistortReportsNonConvergence) {
  Intrinsics in = PiIntrinsics();
  in.distortion = {-5.0, 0, 0, 0, 0};  // folds over: far points have no preimage
  auto r = in.UndistortToNormalised(Eigen::Vector2d(1919, 1079));
  EXPECT_FALSE(r.ok());
  EXPECT_NE(r.error().message.find("did not converge"), std::string::npos);
}

TEST(Camera, ProjectBehindCameraGivesNothing) {
  Camera cam = Camera::FromModel("c", PiIntrinsics(), RigidTransform::Identity());
  EXPECT_FALSE(cam.Project(Eigen::Vector3d(0, 0, -100)).has_value());
  EXPECT_TRUE(cam.Project(Eigen::Vector3d(0, 0, 100)).has_value());
}

TEST(Camera, DltCameraIsOrientedAndCentred) {
  const auto rig = station::testing::MakeRig({.distortion = false});
  const Camera& model = rig.cameras[0];
  // A P with a negative overall scale must still project points in front.
  const Matrix34d P = -3.0 * model.ideal_projection();
  Camera dlt = Camera::FromProjection("d", 1920, 1080, P);
  const Eigen::Vector3d x = rig.workspace_centre;
  ASSERT_TRUE(dlt.Project(x).has_value());
  EXPECT_THAT(*dlt.Project(x), EigenNear(*model.Project(x), 1e-9));
  EXPECT_THAT(dlt.CentreInWorld(), EigenNear(model.CentreInWorld(), 1e-6));
  EXPECT_FALSE(dlt.has_model());
  EXPECT_THROW(dlt.intrinsics(), CheckFailure);
}

}  // namespace
}  // namespace station::core
