// The clock offset estimator against simulated jittery links.
#include "pi-agent/clock_offset.h"

#include <gtest/gtest.h>

#include <random>

namespace station::agent {
namespace {

TEST(ClockOffsetEstimator, EmptyUntilFirstPing) {
  ClockOffsetEstimator e;
  EXPECT_FALSE(e.OffsetUs().has_value());
  e.AddPing(1000, 400);
  ASSERT_TRUE(e.OffsetUs().has_value());
  EXPECT_EQ(*e.OffsetUs(), 600);
  e.Reset();
  EXPECT_FALSE(e.OffsetUs().has_value());
}

TEST(ClockOffsetEstimator, RobustToJitterAndSpikes) {
  // True offset 5 s; one-way delay 200 us + exponential jitter (mean 2 ms)
  // + occasional 50 ms stalls; RTT 400 us + jitter.
  for (uint32_t seed = 1; seed <= 20; ++seed) {
    std::mt19937 rng(seed);
    std::exponential_distribution<double> jitter(1.0 / 2000.0);
    std::uniform_real_distribution<double> uni(0, 1);
    const int64_t offset = 5'000'000;
    ClockOffsetEstimator e;
    int64_t local = 1'000'000;
    for (int i = 0; i < 40; ++i) {
      local += 1'000'000;
      const auto delay = static_cast<int64_t>(200 + jitter(rng) + (uni(rng) < 0.1 ? 50'000 : 0));
      e.AddPing(local + offset - delay, local);
      e.AddRoundTrip(static_cast<int64_t>(400 + jitter(rng)));
      if (i >= 8) {
        ASSERT_NEAR(static_cast<double>(*e.OffsetUs()), static_cast<double>(offset), 1500.0)
            << "seed " << seed << " ping " << i;
      }
    }
  }
}

TEST(ClockOffsetEstimator, FollowsAServerClockStepWithinTheWindow) {
  ClockOffsetEstimator e(4);
  for (int i = 0; i < 4; ++i) e.AddPing(10'000 + i * 1000, i * 1000);
  EXPECT_EQ(*e.OffsetUs(), 10'000);
  // The server restarts with a clock 3 s behind: after a window it is followed.
  for (int i = 4; i < 8; ++i) e.AddPing(-3'000'000 + i * 1000, i * 1000);
  EXPECT_EQ(*e.OffsetUs(), -3'000'000);
}

TEST(ClockOffsetEstimator, RoundTripCorrection) {
  ClockOffsetEstimator e;
  e.AddPing(10'500, 10'000);  // offset 1000 seen through a 500 us one-way delay
  e.AddRoundTrip(1200);
  e.AddRoundTrip(1000);
  e.AddRoundTrip(-5);  // ignored
  EXPECT_EQ(*e.MinRoundTripUs(), 1000);
  EXPECT_EQ(*e.OffsetUs(), 1000);
}

}  // namespace
}  // namespace station::agent
