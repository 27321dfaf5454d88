// Kernel clock readings on the agent's steady clock, and the spec parser.
#include "pi-agent/capture/sensor_clock.h"

#include <gtest/gtest.h>

#include "core/io/clock.h"
#include "pi-agent/capture/source_spec.h"

namespace station::agent {
namespace {

TEST(SensorClock, MonotonicAndBoottimeReadingsMapToSteadyNow) {
  for (KernelClock c : {KernelClock::kMonotonic, KernelClock::kBoottime}) {
    const int64_t before = core::SteadyNowUs();
    const int64_t mapped = KernelClockToSteadyUs(KernelClockNowNs(c), c);
    const int64_t after = core::SteadyNowUs();
    // The instant read lies between the two steady reads (1 us rounding).
    EXPECT_GE(mapped, before - 1);
    EXPECT_LE(mapped, after + 1);
  }
}

TEST(SensorClock, AnInstantTenMillisecondsAgoStaysTenMillisecondsAgo) {
  // Bracketed by steady reads, so a preemption between them can't fail it.
  const int64_t before = core::SteadyNowUs();
  const int64_t ns = KernelClockNowNs(KernelClock::kMonotonic) - 10'000'000;
  const int64_t after = core::SteadyNowUs();
  const int64_t mapped = KernelClockToSteadyUs(ns, KernelClock::kMonotonic);
  EXPECT_GE(mapped, before - 10000 - 1);
  EXPECT_LE(mapped, after - 10000 + 1);
}

TEST(SensorClock, GuessesTheClockOfARecentStampAndRejectsFutureOrStaleOnes) {
  KernelClock c = KernelClock::kBoottime;
  const int64_t now_us = core::SteadyNowUs();
  ASSERT_TRUE(GuessKernelClock(KernelClockNowNs(KernelClock::kMonotonic) - 20'000'000, now_us, &c));
  EXPECT_EQ(c, KernelClock::kMonotonic);  // both fit unless the host suspended: monotonic first
  EXPECT_FALSE(
      GuessKernelClock(KernelClockNowNs(KernelClock::kMonotonic) + 500'000'000, now_us, &c));
  EXPECT_FALSE(GuessKernelClock(1000, now_us, &c));
}

TEST(SourceSpec, SplitsItemsAndNamesTheKeyInErrors) {
  auto items = SplitSpec("/dev/video2,width=640,,fps=30", "v4l2", true);
  ASSERT_TRUE(items.ok()) << items.error().message;
  ASSERT_EQ(items->size(), 3u);
  EXPECT_EQ((*items)[0].key, "");
  EXPECT_EQ((*items)[0].value, "/dev/video2");
  EXPECT_EQ((*items)[2].key, "fps");
  EXPECT_TRUE(SplitSpec("", "rpicam", false)->empty());
  EXPECT_EQ(SplitSpec("width", "rpicam", false).error().message,
            "rpicam: 'width': expected key=value");
  EXPECT_EQ(SpecInt("v4l2", {"width", "6x"}, 16, 8192).error().message,
            "v4l2: width: expected an integer in [16, 8192], got '6x'");
  EXPECT_EQ(SpecNumber("rpicam", {"settle", "-1"}, 0, 60).error().message,
            "rpicam: settle: expected a number in [0, 60], got '-1'");
  EXPECT_EQ(SpecBool("rpicam", {"lock", "maybe"}).error().message,
            "rpicam: lock: expected on or off, got 'maybe'");
  EXPECT_TRUE(*SpecBool("rpicam", {"lock", "off"}) == false);
}

}  // namespace
}  // namespace station::agent
