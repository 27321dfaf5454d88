// Tests of DLT calibration and projection-matrix decomposition.
#include "core/dlt.h"

#include <gtest/gtest.h>

#include <random>

#include "tests/support/matchers.h"
#include "tests/support/synthetic_rig.h"

namespace station::core {
namespace {

using station::testing::EigenNear;
using station::testing::PoseNear;

std::vector<Eigen::Vector3d> RandomCloud(std::mt19937& rng, const Eigen::Vector3d& c, int n) {
  std::uniform_real_distribution<double> u(-200, 200);
  std::vector<Eigen::Vector3d> pts;
  for (int i = 0; i < n; ++i) pts.push_back(c + Eigen::Vector3d(u(rng), u(rng), u(rng)));
  return pts;
}

TEST(CalibrateDlt, RecoversProjectionOfRandomCameras) {
  for (int seed = 0; seed < 100; ++seed) {
    STATION_TRIAL_SEED(seed);
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> spread(40, 100), dist(600, 1200), f(900, 2000);
    const auto rig = station::testing::MakeRig({.num_cameras = 2,
                                                .focal_px = f(rng),
                                                .distance_mm = dist(rng),
                                                .spread_deg = spread(rng),
                                                .distortion = false});
    const Camera& cam = rig.cameras[seed % 2];
    const auto X = RandomCloud(rng, rig.workspace_centre, 12);
    std::vector<Eigen::Vector2d> x;
    for (const auto& p : X) x.push_back(*cam.Project(p));
    auto dlt = CalibrateDlt(X, x);
    ASSERT_TRUE(dlt.ok()) << dlt.error().message;
    EXPECT_LT(dlt->rms_px, 1e-6);
    Matrix34d expected = cam.ideal_projection();
    expected /= expected.block<1, 3>(2, 0).norm();
    EXPECT_THAT(dlt->P, EigenNear(expected, 1e-6 * expected.cwiseAbs().maxCoeff()));

    auto dec = DecomposeProjection(dlt->P);
    ASSERT_TRUE(dec.ok());
    EXPECT_THAT(dec->K, EigenNear(cam.intrinsics().K, 1e-4));
    EXPECT_THAT(dec->camera_from_world, PoseNear(cam.camera_from_world(), 1e-6, 1e-4));
  }
}

TEST(CalibrateDlt, NoiseGivesReprojectionRmsNearNoise) {
  std::mt19937 rng(7);
  const auto rig = station::testing::MakeRig({.distortion = false});
  const auto X = RandomCloud(rng, rig.workspace_centre, 200);
  std::normal_distribution<double> noise(0, 0.5);
  std::vector<Eigen::Vector2d> x;
  for (const auto& p : X)
    x.push_back(*rig.cameras[0].Project(p) + Eigen::Vector2d(noise(rng), noise(rng)));
  auto dlt = CalibrateDlt(X, x);
  ASSERT_TRUE(dlt.ok());
  // 2n residuals, 11 parameters: expected RMS = sigma * sqrt(2) * sqrt(1 - 11/(2n)).
  EXPECT_NEAR(dlt->rms_px, 0.5 * std::sqrt(2.0) * std::sqrt(1 - 11.0 / 400), 0.08);
}

TEST(CalibrateDlt, RejectsTooFewCoplanarAndMismatched) {
  std::vector<Eigen::Vector3d> X = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {1, 1, 0}};
  std::vector<Eigen::Vector2d> x(5, Eigen::Vector2d(1, 1));
  auto r = CalibrateDlt(X, x);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error().message.find("at least 6"), std::string::npos);

  std::vector<Eigen::Vector3d> planar;
  for (int i = 0; i < 8; ++i) planar.push_back(Eigen::Vector3d(i, i * i % 5, 0));
  r = CalibrateDlt(planar, std::vector<Eigen::Vector2d>(8, Eigen::Vector2d(1, 2)));
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error().message.find("coplanar"), std::string::npos);

  r = CalibrateDlt(planar, std::vector<Eigen::Vector2d>(7, Eigen::Vector2d(1, 2)));
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error().message.find("image points"), std::string::npos);
}

TEST(DecomposeProjection, RejectsSingularMatrix) {
  Matrix34d P = Matrix34d::Zero();
  P(0, 3) = 1;
  EXPECT_FALSE(DecomposeProjection(P).ok());
}

}  // namespace
}  // namespace station::core
