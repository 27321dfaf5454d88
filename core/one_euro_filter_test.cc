// Tests of the One-Euro filter: jitter reduction when still, small lag when
// moving, pass-through on restart, and options validation.
#include "core/one_euro_filter.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

namespace station::core {
namespace {

TEST(OneEuroAlpha, MatchesClosedForm) {
  // tau = 1/(2 pi) s for 1 Hz; alpha = 1 / (1 + tau / dt).
  const double dt = 0.01;
  EXPECT_NEAR(OneEuroAlpha(1.0, dt), 1.0 / (1.0 + (1.0 / (2.0 * M_PI)) / dt), 1e-15);
  EXPECT_GT(OneEuroAlpha(100.0, dt), OneEuroAlpha(1.0, dt));
}

TEST(OneEuroOptions, RejectsBadValues) {
  EXPECT_TRUE(OneEuroOptions{}.Validate().ok());
  EXPECT_FALSE((OneEuroOptions{0.0, 0.1, 1.0}).Validate().ok());
  EXPECT_FALSE((OneEuroOptions{1.0, -0.1, 1.0}).Validate().ok());
  EXPECT_FALSE((OneEuroOptions{1.0, 0.1, 0.0}).Validate().ok());
  EXPECT_FALSE((OneEuroOptions{NAN, 0.1, 1.0}).Validate().ok());
}

TEST(OneEuroVectorFilter, ReducesJitterOfAStillPoint) {
  const unsigned seed = 42;
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, 0.2);
  OneEuroVectorFilter filter(OneEuroOptions{1.0, 0.02, 1.0});
  const Eigen::Vector3d truth(10, 20, 30);
  double raw2 = 0, filtered2 = 0;
  int n = 0;
  for (int i = 0; i < 600; ++i) {
    const Eigen::Vector3d x = truth + Eigen::Vector3d(noise(rng), noise(rng), noise(rng));
    const Eigen::Vector3d y = filter.Filter(x, i / 60.0);
    if (i >= 60) {
      raw2 += (x - truth).squaredNorm();
      filtered2 += (y - truth).squaredNorm();
      ++n;
    }
  }
  EXPECT_LT(std::sqrt(filtered2 / n), 0.35 * std::sqrt(raw2 / n)) << "seed " << seed;
}

TEST(OneEuroVectorFilter, FollowsFastMotionWithSmallLag) {
  // At 200 mm/s a high beta lifts the cutoff so the lag stays well under what a
  // fixed 1 Hz low-pass would give (v * tau = 200 / (2 pi) ~ 32 mm).
  OneEuroVectorFilter adaptive(OneEuroOptions{1.0, 0.5, 1.0});
  OneEuroVectorFilter fixed(OneEuroOptions{1.0, 0.0, 1.0});
  Eigen::Vector3d a, f, x;
  for (int i = 0; i <= 240; ++i) {
    const double t = i / 120.0;
    x = Eigen::Vector3d(200.0 * t, 0, 0);
    a = adaptive.Filter(x, t);
    f = fixed.Filter(x, t);
  }
  EXPECT_LT((a - x).norm(), 3.0);
  EXPECT_GT((f - x).norm(), 20.0);
}

TEST(OneEuroVectorFilter, PassesThroughFirstSampleAndRestartsOnTimeReversal) {
  OneEuroVectorFilter filter;
  EXPECT_EQ(filter.Filter(Eigen::Vector3d(1, 2, 3), 1.0), Eigen::Vector3d(1, 2, 3));
  filter.Filter(Eigen::Vector3d(5, 5, 5), 1.1);
  EXPECT_EQ(filter.Filter(Eigen::Vector3d(9, 9, 9), 0.5), Eigen::Vector3d(9, 9, 9));
  filter.Reset();
  EXPECT_EQ(filter.Filter(Eigen::Vector3d(-1, 0, 0), 2.0), Eigen::Vector3d(-1, 0, 0));
}

TEST(OneEuroRotationFilter, SmoothsJitterAndConvergesToAStep) {
  const unsigned seed = 7;
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, 0.01);  // rad
  OneEuroRotationFilter filter(OneEuroOptions{1.0, 0.1, 1.0});
  const Eigen::Quaterniond truth(Eigen::AngleAxisd(0.4, Eigen::Vector3d::UnitZ()));
  double raw = 0, filtered = 0;
  for (int i = 0; i < 600; ++i) {
    const Eigen::Vector3d w(noise(rng), noise(rng), noise(rng));
    const Eigen::Quaterniond q =
        truth * Eigen::Quaterniond(Eigen::AngleAxisd(w.norm(), w.normalized()));
    // Alternate signs: q and -q are the same rotation and must filter alike.
    const Eigen::Quaterniond y =
        filter.Filter(i % 2 ? q : Eigen::Quaterniond(-q.coeffs()), i / 60.0);
    if (i >= 60) {
      raw += truth.angularDistance(q);
      filtered += truth.angularDistance(y);
    }
  }
  EXPECT_LT(filtered, 0.5 * raw) << "seed " << seed;
  const Eigen::Quaterniond step(Eigen::AngleAxisd(1.2, Eigen::Vector3d::UnitX()));
  Eigen::Quaterniond y;
  for (int i = 600; i < 1200; ++i) y = filter.Filter(step, i / 60.0);
  EXPECT_LT(step.angularDistance(y), 1e-3);
}

}  // namespace
}  // namespace station::core
