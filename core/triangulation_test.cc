// Tests of N-view triangulation.
#include "core/triangulation.h"

#include <gtest/gtest.h>

#include <random>

#include "tests/support/matchers.h"
#include "tests/support/synthetic_rig.h"

namespace station::core {
namespace {

using station::testing::EigenNear;

std::vector<ViewObservation> Views(const std::vector<Camera>& cams, const Eigen::Vector3d& X,
                                   double noise_px, std::mt19937& rng) {
  std::normal_distribution<double> n(0, noise_px);
  std::vector<ViewObservation> views;
  for (const auto& c : cams) {
    const Eigen::Vector2d px = (c.ideal_projection() * X.homogeneous()).hnormalized();
    views.push_back({c.ideal_projection(), px + (noise_px > 0 ? Eigen::Vector2d(n(rng), n(rng))
                                                              : Eigen::Vector2d::Zero())});
  }
  return views;
}

TEST(Triangulate, ExactRoundTripForRandomRigsAndPoints) {
  for (int seed = 0; seed < 200; ++seed) {
    STATION_TRIAL_SEED(seed);
    std::mt19937 rng(seed);
    std::uniform_int_distribution<int> ncam(2, 6);
    std::uniform_real_distribution<double> u(-250, 250);
    const auto rig = station::testing::MakeRig(
        {.num_cameras = ncam(rng), .spread_deg = 50, .distortion = false});
    const Eigen::Vector3d X = rig.workspace_centre + Eigen::Vector3d(u(rng), u(rng), u(rng));
    auto t = Triangulate(Views(rig.cameras, X, 0, rng));
    ASSERT_TRUE(t.has_value());
    EXPECT_THAT(t->point_in_world, EigenNear(X, 1e-6));
    EXPECT_LT(t->rms_px, 1e-6);
    EXPECT_EQ(t->residuals_px.size(), rig.cameras.size());
  }
}

TEST(Triangulate, RefinementBeatsLinearUnderNoise) {
  std::mt19937 rng(3);
  const auto rig = station::testing::MakeRig({.num_cameras = 3, .distortion = false});
  double lin2 = 0, gn2 = 0;
  std::uniform_real_distribution<double> u(-200, 200);
  for (int i = 0; i < 500; ++i) {
    const Eigen::Vector3d X = rig.workspace_centre + Eigen::Vector3d(u(rng), u(rng), u(rng));
    auto views = Views(rig.cameras, X, 1.0, rng);
    // Scale one P: the algebraic linear solution is not scale invariant per
    // view, the geometric refinement is.
    views[0].P *= 1e3;
    gn2 += (Triangulate(views)->point_in_world - X).squaredNorm();
    lin2 += (*TriangulateLinear(views) - X).squaredNorm();
  }
  EXPECT_LE(gn2, lin2 * 1.001);
  EXPECT_LT(std::sqrt(gn2 / 500), 1.5);  // ~1 px / 1300 px * 750 mm * sqrt(3) ≈ 1 mm
}

TEST(Triangulate, NothingForOneViewOrParallelRays) {
  std::mt19937 rng(1);
  const auto rig = station::testing::MakeRig({.num_cameras = 2, .distortion = false});
  auto views = Views(rig.cameras, rig.workspace_centre, 0, rng);
  EXPECT_FALSE(Triangulate({views[0]}).has_value());
  EXPECT_FALSE(Triangulate({}).has_value());
  // Two cameras 0.5 mm apart looking at a point 900 mm away: rays ~0.03 deg apart.
  auto close =
      station::testing::MakeRig({.num_cameras = 2, .spread_deg = 0.03, .distortion = false});
  EXPECT_FALSE(Triangulate(Views(close.cameras, close.workspace_centre, 0, rng)).has_value());
}

}  // namespace
}  // namespace station::core
