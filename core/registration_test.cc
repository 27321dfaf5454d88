// Tests of paired-point registration and Fitzpatrick's TRE prediction.
#include "core/registration.h"

#include <gtest/gtest.h>

#include <random>

#include "tests/support/matchers.h"

namespace station::core {
namespace {

using station::testing::PoseNear;

TEST(RegisterPairedPoints, ExactAndNoisy) {
  std::mt19937 rng(2);
  std::uniform_real_distribution<double> u(-80, 80);
  const RigidTransform truth =
      RigidTransform::FromQuaternion(Eigen::Quaterniond(0.9, 0.1, -0.3, 0.2), {10, -200, 55});
  std::vector<PairedPoint> pts;
  for (int i = 0; i < 6; ++i) {
    const Eigen::Vector3d world(u(rng), u(rng), u(rng));
    pts.push_back({i + 1, truth * world, world});
  }
  auto r = RegisterPairedPoints(pts);
  ASSERT_TRUE(r.ok());
  EXPECT_THAT(r->ct_from_world, PoseNear(truth, 1e-8, 1e-8));
  EXPECT_LT(r->fre_mm, 1e-9);
  ASSERT_EQ(r->points.size(), pts.size());
  for (size_t i = 0; i < pts.size(); ++i) {
    EXPECT_EQ(r->points[i].id, pts[i].id);
    EXPECT_EQ(r->points[i].world, pts[i].world);
    EXPECT_LT(r->points[i].error_mm, 1e-9);
  }
}

// Monte-Carlo check of the FRE and TRE formulas of Fitzpatrick, West & Maurer
// (1998): <FRE^2> = (1 - 2/N) FLE^2 and TRE^2(r) from eq. (46).
TEST(PredictedTreMm, AgreesWithMonteCarlo) {
  std::mt19937 rng(4);
  std::normal_distribution<double> noise(0, 0.5 / std::sqrt(3.0));  // FLE 0.5 mm RMS (3D)
  const std::vector<Eigen::Vector3d> fiducials = {
      {-60, 0, 0}, {60, 10, 0}, {0, 70, 20}, {10, -50, 40}, {0, 0, -45}};
  const Eigen::Vector3d target(120, 80, 60);
  double fre2 = 0, tre2 = 0;
  const int trials = 4000;
  for (int t = 0; t < trials; ++t) {
    std::vector<PairedPoint> pts;
    for (size_t i = 0; i < fiducials.size(); ++i) {
      pts.push_back({static_cast<int>(i), fiducials[i],
                     fiducials[i] + Eigen::Vector3d(noise(rng), noise(rng), noise(rng))});
    }
    auto r = RegisterPairedPoints(pts);
    ASSERT_TRUE(r.ok());
    fre2 += r->fre_mm * r->fre_mm;
    tre2 += (r->ct_from_world * target - target).squaredNorm();
  }
  const double n = static_cast<double>(fiducials.size());
  EXPECT_NEAR(std::sqrt(fre2 / trials), 0.5 * std::sqrt(1 - 2 / n), 0.02);
  const double predicted = PredictedTreMm(fiducials, 0.5, target);
  EXPECT_NEAR(std::sqrt(tre2 / trials), predicted, 0.05 * predicted);
  EXPECT_NEAR(EstimateFleFromFre(0.5 * std::sqrt(1 - 2 / n), fiducials.size()), 0.5, 1e-12);
}

TEST(RegisterPairedPoints, RejectsBadInput) {
  EXPECT_FALSE(RegisterPairedPoints({{1, {0, 0, 0}, {0, 0, 0}}, {2, {1, 0, 0}, {1, 0, 0}}}).ok());
  auto dup = RegisterPairedPoints(
      {{1, {0, 0, 0}, {0, 0, 0}}, {1, {1, 0, 0}, {1, 0, 0}}, {3, {0, 1, 0}, {0, 1, 0}}});
  ASSERT_FALSE(dup.ok());
  EXPECT_NE(dup.error().message.find("duplicate"), std::string::npos);
  auto line = RegisterPairedPoints(
      {{1, {0, 0, 0}, {0, 0, 0}}, {2, {1, 0, 0}, {1, 0, 0}}, {3, {2, 0, 0}, {2, 0, 0}}});
  ASSERT_FALSE(line.ok());
  EXPECT_NE(line.error().message.find("collinear"), std::string::npos);
}

}  // namespace
}  // namespace station::core
