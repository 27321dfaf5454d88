// Tests of the frame-set hand-over between the tracking thread and a job.
#include "server/tracking/frame_set_tap.h"

#include <gtest/gtest.h>

#include <thread>

namespace station::server::tracking {
namespace {

FrameSet SetAt(int64_t t_us) {
  FrameSet s;
  s.t_us = t_us;
  return s;
}

TEST(FrameSetTap, KeepsTheNewestWhenTheReaderFallsBehind) {
  FrameSetTap tap(2);
  for (int64_t t = 1; t <= 5; ++t) tap.Offer(SetAt(t));
  const auto sets = tap.Take(std::chrono::milliseconds(0));
  ASSERT_EQ(sets.size(), 2u);
  EXPECT_EQ(sets[0].t_us, 4);
  EXPECT_EQ(sets[1].t_us, 5);
  EXPECT_EQ(tap.dropped(), 3);
  EXPECT_TRUE(tap.Take(std::chrono::milliseconds(5)).empty());
}

TEST(FrameSetTap, ATakeWakesWhenASetIsOffered) {
  FrameSetTap tap;
  std::thread offer([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    tap.Offer(SetAt(7));
  });
  const auto sets = tap.Take(std::chrono::seconds(30));  // returns with the set, not at 30 s
  offer.join();
  ASSERT_EQ(sets.size(), 1u);
  EXPECT_EQ(sets[0].t_us, 7);
}

}  // namespace
}  // namespace station::server::tracking
