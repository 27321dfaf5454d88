// Tests of the capture-time pairing helpers.
#include "calib/capture_pairing.h"

#include <gtest/gtest.h>

namespace station::calib {
namespace {

TEST(HalfMedianPeriodUs, HalfTheMedianOfDistinctIntervals) {
  // Intervals 10, 10, 40 (the repeated 20 is not an interval): median 10.
  EXPECT_EQ(HalfMedianPeriodUs({0, 10, 20, 20, 60}), 5);
  EXPECT_EQ(HalfMedianPeriodUs({0, 33'333, 66'666}), 16'666);
}

TEST(HalfMedianPeriodUs, AtLeastOneMicrosecond) {
  EXPECT_EQ(HalfMedianPeriodUs({}), 1);
  EXPECT_EQ(HalfMedianPeriodUs({5, 5, 5}), 1);
  EXPECT_EQ(HalfMedianPeriodUs({0, 1, 2}), 1);
}

TEST(NearestInTime, PicksTheNearestWithinTolerance) {
  const std::vector<int64_t> t{100, 200, 300};
  auto time = [](int64_t x) { return x; };
  EXPECT_EQ(*NearestInTime(t, 190, 20, time), 200);
  EXPECT_EQ(*NearestInTime(t, 110, 20, time), 100);
  EXPECT_EQ(*NearestInTime(t, 150, 50, time), 200);  // a tie goes to the later
  EXPECT_EQ(*NearestInTime(t, 320, 20, time), 300);
  EXPECT_EQ(NearestInTime(t, 250, 20, time), nullptr);
  EXPECT_EQ(NearestInTime(std::vector<int64_t>{}, 250, 20, time), nullptr);
}

}  // namespace
}  // namespace station::calib
