// Tests of the capture-time synchroniser: complete sets, missing and lost
// cameras, late and duplicate frames, free-running cameras, deadlines.
#include "server/tracking/synchroniser.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <random>

namespace station::server::tracking {
namespace {

TimedFrame Frame(size_t camera, int64_t t_us, int64_t receipt_us, int64_t seq = 0) {
  TimedFrame f;
  f.camera_index = camera;
  f.frame.camera = "cam" + std::to_string(camera);
  f.frame.seq = seq;
  f.frame.t_us = t_us;
  f.receipt_us = receipt_us;
  return f;
}

// All cameras said hello at time 0.
void AllLive(Synchroniser& sync, size_t n) {
  for (size_t c = 0; c < n; ++c) sync.MarkLive(c, 0);
}

SynchroniserOptions Options(double fps = 100) {
  SynchroniserOptions o;
  o.fps = fps;
  o.max_wait_us = 10000;
  return o;
}

TEST(SynchroniserOptions, DerivesWindowFromFrameRateAndValidates) {
  EXPECT_EQ(Options(100).EffectiveWindowUs(), 5000);
  SynchroniserOptions derived;
  derived.fps = 100;
  EXPECT_EQ(derived.EffectiveMaxWaitUs(), 50000);
  derived.fps = 5;
  EXPECT_EQ(derived.EffectiveMaxWaitUs(), 200000);
  SynchroniserOptions o;
  o.window_us = 1234;
  EXPECT_EQ(o.EffectiveWindowUs(), 1234);
  EXPECT_TRUE(o.Validate().ok());
  o.window_us = -1;
  EXPECT_FALSE(o.Validate().ok());
  SynchroniserOptions bad_fps;
  bad_fps.fps = 0;
  EXPECT_FALSE(bad_fps.Validate().ok());
  SynchroniserOptions bad_live;
  bad_live.live_timeout_us = 0;
  EXPECT_FALSE(bad_live.Validate().ok());
}

TEST(Synchroniser, EmitsAsSoonAsAllLiveCamerasReported) {
  Synchroniser sync(3, Options());
  AllLive(sync, 3);
  // Warm up: every camera live.
  for (size_t c = 0; c < 3; ++c) sync.Add(Frame(c, 0 + static_cast<int64_t>(c) * 100, 10), 10);
  EXPECT_EQ(sync.stats().sets_emitted, 1);
  EXPECT_TRUE(sync.Add(Frame(0, 10000, 20000), 20000).empty());
  EXPECT_TRUE(sync.Add(Frame(2, 10300, 20001), 20001).empty());
  auto sets = sync.Add(Frame(1, 9800, 20002), 20002);
  ASSERT_EQ(sets.size(), 1u);
  EXPECT_EQ(sets[0].frames.size(), 3u);
  EXPECT_EQ(sets[0].t_us, (10000 + 10300 + 9800) / 3);
  EXPECT_EQ(sets[0].last_receipt_us, 20002);
  EXPECT_EQ(sets[0].frames[0].camera_index, 0u);  // sorted by camera
  EXPECT_EQ(sync.pending(), 0u);
}

TEST(Synchroniser, ClosesAtTheDeadlineWhenALiveCameraNeverReports) {
  Synchroniser sync(2, Options());
  AllLive(sync, 2);
  sync.Add(Frame(0, 0, 0), 0);
  sync.Add(Frame(1, 0, 0), 0);
  EXPECT_TRUE(sync.Add(Frame(0, 10000, 10000), 10000).empty());
  EXPECT_EQ(sync.NextDeadlineUs(), 20000);
  EXPECT_TRUE(sync.Poll(19999).empty());
  auto sets = sync.Poll(20000);
  ASSERT_EQ(sets.size(), 1u);
  EXPECT_EQ(sets[0].frames.size(), 1u);
  EXPECT_EQ(sync.stats().incomplete_sets, 1);
}

// Genlocked 15 fps cameras whose frames reach the server 20 and 25 ms after
// capture: when camera 1 drops a frame, the instant goes out once camera 1's
// frame would have arrived (25 ms + the 5 ms slack after capture), not a
// whole blind wait (a frame period at 15 fps) after camera 0's frame.
TEST(Synchroniser, GivesUpOnADroppedFrameOnceItsCameraWouldHaveDeliveredIt) {
  SynchroniserOptions o;
  o.fps = 15;
  Synchroniser sync(2, o);
  AllLive(sync, 2);
  const int64_t period = 66'667;
  for (int64_t k = 0; k < 6; ++k) {
    sync.Add(Frame(0, k * period, k * period + 20'000), k * period + 20'000);
    ASSERT_EQ(sync.Add(Frame(1, k * period, k * period + 25'000), k * period + 25'000).size(), 1u);
  }
  ASSERT_EQ(sync.ArrivalDelayUs(1), 25'000);
  const int64_t t = 6 * period;  // camera 1 dropped this one
  EXPECT_TRUE(sync.Add(Frame(0, t, t + 20'000), t + 20'000).empty());
  EXPECT_EQ(sync.NextDeadlineUs(), t + 25'000 + o.arrival_slack_us);
  EXPECT_LT(sync.NextDeadlineUs(), t + 20'000 + sync.max_wait_us());  // what it waited before
  EXPECT_TRUE(sync.Poll(t + 29'999).empty());
  auto sets = sync.Poll(t + 30'000);
  ASSERT_EQ(sets.size(), 1u);
  EXPECT_EQ(sets[0].frames.size(), 1u);
  EXPECT_EQ(sync.stats().timed_out_sets, 1);
  // Its next frame is on time and joins the next instant.
  sync.Add(Frame(0, t + period, t + period + 20'000), t + period + 20'000);
  sets = sync.Add(Frame(1, t + period, t + period + 25'000), t + period + 25'000);
  ASSERT_EQ(sets.size(), 1u);
  EXPECT_EQ(sets[0].frames.size(), 2u);
  EXPECT_EQ(sync.stats().late_frames, 0);
}

// A loaded agent whose frames come 150 ms after capture, the other's 20 ms,
// at 15 fps: once its delay is known, every instant waits for it (beyond the
// 67 ms blind wait, which emitted its instants without it and then refused
// its frames as late), and its frames are not lost.
TEST(Synchroniser, WaitsForAConsistentlySlowCameraPastTheBlindWait) {
  SynchroniserOptions o;
  o.fps = 15;
  Synchroniser sync(2, o);
  AllLive(sync, 2);
  const int64_t period = 66'667;
  struct Arrival {
    int64_t receipt, t;
    size_t camera;
  };
  std::vector<Arrival> arrivals;
  for (int64_t k = 0; k < 14; ++k) {
    arrivals.push_back({k * period + 20'000, k * period, 0});
    arrivals.push_back({k * period + 150'000, k * period, 1});
  }
  std::sort(arrivals.begin(), arrivals.end(),
            [](const Arrival& a, const Arrival& b) { return a.receipt < b.receipt; });
  std::vector<FrameSet> sets;
  int64_t late_after_warm_up = -1;
  for (const auto& a : arrivals) {
    for (auto& s : sync.Poll(a.receipt)) sets.push_back(std::move(s));
    for (auto& s : sync.Add(Frame(a.camera, a.t, a.receipt), a.receipt))
      sets.push_back(std::move(s));
    if (a.camera == 1 && a.t == 4 * period) late_after_warm_up = sync.stats().late_frames;
  }
  // The first frames of camera 1 come before its delay is known: late.
  EXPECT_GE(late_after_warm_up, 1);
  EXPECT_EQ(sync.stats().late_frames, late_after_warm_up);
  size_t complete = 0;
  for (const auto& s : sets) {
    if (s.t_us > 4 * period) {
      EXPECT_EQ(s.frames.size(), 2u) << "instant " << s.t_us;
      EXPECT_EQ(s.last_receipt_us, s.t_us + 150'000);  // out as its last frame came
      ++complete;
    }
  }
  EXPECT_EQ(complete, 9u);
}

TEST(Synchroniser, ANewerFrameOfTheMissingCameraClosesTheOlderInstant) {
  // Camera 1 dropped the frame of t = 10 ms; its 20 ms frame proves it.
  Synchroniser sync(2, Options());
  AllLive(sync, 2);
  sync.Add(Frame(0, 0, 0), 0);
  sync.Add(Frame(1, 0, 0), 0);
  EXPECT_TRUE(sync.Add(Frame(0, 10000, 10000), 10000).empty());
  auto sets = sync.Add(Frame(1, 20000, 10001), 10001);
  ASSERT_EQ(sets.size(), 1u);
  EXPECT_EQ(sets[0].t_us, 10000);
  EXPECT_EQ(sync.pending(), 1u);  // the 20 ms instant waits for camera 0
  sets = sync.Add(Frame(0, 20000, 10002), 10002);
  ASSERT_EQ(sets.size(), 1u);
  EXPECT_EQ(sets[0].frames.size(), 2u);
}

TEST(Synchroniser, StaleAndLostCamerasDoNotHoldSetsBack) {
  SynchroniserOptions o = Options();
  o.live_timeout_us = 150000;
  Synchroniser sync(3, o);
  AllLive(sync, 3);
  for (size_t c = 0; c < 3; ++c) sync.Add(Frame(c, 0, 0), 0);
  // Camera 2 goes quiet: within the live timeout sets wait for the deadline...
  sync.Add(Frame(0, 10000, 10000), 10000);
  EXPECT_TRUE(sync.Add(Frame(1, 10000, 10000), 10000).empty());
  EXPECT_EQ(sync.Poll(20000).size(), 1u);
  // ...after it, they go out as soon as the live cameras reported.
  sync.Add(Frame(0, 155000, 155000), 155000);
  EXPECT_EQ(sync.Add(Frame(1, 155000, 155000), 155000).size(), 1u);
  // Lost (disconnected) takes effect at once.
  Synchroniser sync2(2, Options());
  AllLive(sync2, 2);
  sync2.Add(Frame(0, 0, 0), 0);
  sync2.Add(Frame(1, 0, 0), 0);
  EXPECT_TRUE(sync2.Add(Frame(0, 10000, 10000), 10000).empty());
  sync2.MarkLost(1);
  EXPECT_EQ(sync2.Poll(10001).size(), 1u);
}

TEST(Synchroniser, DropsLateAndDuplicateFrames) {
  Synchroniser sync(2, Options());
  AllLive(sync, 2);
  sync.Add(Frame(0, 0, 0), 0);
  sync.Add(Frame(1, 0, 0), 0);
  sync.Add(Frame(0, 10000, 10000), 10000);
  EXPECT_EQ(sync.Poll(20000).size(), 1u);                        // camera 1 missed the deadline
  EXPECT_TRUE(sync.Add(Frame(1, 10100, 20001), 20001).empty());  // arrives late
  EXPECT_EQ(sync.stats().late_frames, 1);
  EXPECT_EQ(sync.pending(), 0u);
  sync.Add(Frame(0, 30000, 30000), 30000);
  sync.Add(Frame(0, 30001, 30001), 30001);  // same instant again
  EXPECT_EQ(sync.stats().duplicate_frames, 1);
}

TEST(Synchroniser, PairsFreeRunningCamerasByNearestCaptureTime) {
  // Two 100 Hz cameras with a 3.7 ms phase offset and jittery arrival order:
  // every set must hold one frame of each, taken 3.7 ms apart.
  const unsigned seed = 1234;
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int64_t> jitter(0, 3000);
  Synchroniser sync(2, Options(100));
  AllLive(sync, 2);
  std::vector<FrameSet> sets;
  for (int i = 0; i < 200; ++i) {
    const int64_t t0 = i * 10000, t1 = i * 10000 + 3700;
    TimedFrame a = Frame(0, t0, t0 + 1000 + jitter(rng), i);
    TimedFrame b = Frame(1, t1, t1 + 1000 + jitter(rng), i);
    if (a.receipt_us > b.receipt_us) std::swap(a, b);
    for (auto* f : {&a, &b}) {
      for (auto& s : sync.Add(*f, f->receipt_us)) sets.push_back(std::move(s));
    }
  }
  for (auto& s : sync.Flush()) sets.push_back(std::move(s));
  ASSERT_EQ(sets.size(), 200u) << "seed " << seed;
  for (const auto& s : sets) {
    ASSERT_EQ(s.frames.size(), 2u) << "seed " << seed;
    EXPECT_EQ(s.frames[1].frame.t_us - s.frames[0].frame.t_us, 3700);
  }
  for (size_t i = 1; i < sets.size(); ++i) EXPECT_GT(sets[i].t_us, sets[i - 1].t_us);
}

// Two free-running cameras at `fps` with a capture-phase offset of `phase_us`,
// frames arriving 2 ms after capture; returns the emitted sets.
std::vector<FrameSet> RunFreeRunning(Synchroniser& sync, double fps, int64_t phase_us, int frames) {
  std::vector<FrameSet> sets;
  const auto period = static_cast<int64_t>(1e6 / fps);
  for (int i = 0; i < frames; ++i) {
    for (size_t c = 0; c < 2; ++c) {
      const int64_t t = i * period + (c == 1 ? phase_us : 0);
      for (auto& s : sync.Add(Frame(c, t, t + 2000, i), t + 2000)) sets.push_back(std::move(s));
    }
  }
  for (auto& s : sync.Flush()) sets.push_back(std::move(s));
  return sets;
}

size_t CompleteSets(const std::vector<FrameSet>& sets) {
  return static_cast<size_t>(std::count_if(sets.begin(), sets.end(),
                                           [](const FrameSet& s) { return s.frames.size() == 2; }));
}

TEST(Synchroniser, WindowFollowsTheCamerasMeasuredRateNotTheNominalOne) {
  // Cameras at 10 fps, 40 ms out of phase, on a server told 30 fps: the 16.7 ms
  // nominal window would pair nothing; the measured 100 ms period pairs all.
  SynchroniserOptions o;
  o.fps = 30;
  Synchroniser sync(2, o);
  AllLive(sync, 2);
  EXPECT_EQ(sync.window_us(), 16666);  // half of 33,333 us
  const auto sets = RunFreeRunning(sync, 10, 40000, 100);
  EXPECT_EQ(sync.FramePeriodUs(0), 100000);
  EXPECT_EQ(sync.window_us(), 50000);
  EXPECT_EQ(sync.max_wait_us(), 100000);
  // Until three intervals are measured the nominal window splits the pairs.
  EXPECT_GE(CompleteSets(sets), 96u);
  EXPECT_EQ(sync.stats().duplicate_frames, 0);
}

// Two genlocked 15 fps agents on a loaded host, each delivering half the
// slots, never the same ones: camera 0 slots 0, 1, 3 of every 6, camera 1
// slots 2, 4, 5, so each one's intervals are 1, 2 and 3 slots. Their period
// is still one slot, so the window stays half a slot and captures of
// neighbouring slots never share a set (the median, two slots, made a
// 66.7 ms window, and paired captures 66.7 ms apart).
TEST(Synchroniser, CamerasDroppingHalfTheirFramesKeepTheirPeriod) {
  SynchroniserOptions o;
  o.fps = 15;
  Synchroniser sync(2, o);
  AllLive(sync, 2);
  const int64_t period = 66'667;
  std::vector<FrameSet> sets;
  auto collect = [&](std::vector<FrameSet> out) {
    for (auto& s : out) sets.push_back(std::move(s));
  };
  for (int64_t slot = 0; slot < 60; ++slot) {
    const int64_t t = slot * period, receipt = t + 20'000;
    const int64_t phase = slot % 6;
    collect(sync.Poll(receipt));
    if (phase == 0 || phase == 1 || phase == 3) collect(sync.Add(Frame(0, t, receipt), receipt));
    if (phase == 2 || phase == 4 || phase == 5) collect(sync.Add(Frame(1, t, receipt), receipt));
  }
  collect(sync.Flush());
  EXPECT_EQ(sync.FramePeriodUs(0), period);
  EXPECT_EQ(sync.FramePeriodUs(1), period);
  EXPECT_EQ(sync.window_us(), period / 2);
  EXPECT_EQ(sets.size(), 60u);
  for (const auto& s : sets) {
    EXPECT_EQ(s.frames.size(), 1u) << "captures of two slots paired at " << s.t_us;
  }
}

TEST(Synchroniser, AnnouncedRateSetsTheWindowBeforeAnyFrame) {
  SynchroniserOptions o;
  o.fps = 30;
  Synchroniser sync(2, o);
  sync.MarkLive(0, 0, 10);
  sync.MarkLive(1, 0, 10);
  EXPECT_EQ(sync.window_us(), 50000);
  const auto sets = RunFreeRunning(sync, 10, 45000, 50);
  EXPECT_EQ(CompleteSets(sets), 50u);
}

TEST(Synchroniser, MixedRatesUseTheFastestCamerasHalfPeriod) {
  // A 40 fps and a 10 fps camera: the window must stay below the fast one's
  // period (25 ms) or two of its captures would share a set.
  SynchroniserOptions o;
  o.fps = 30;
  Synchroniser sync(2, o);
  sync.MarkLive(0, 0, 40);
  sync.MarkLive(1, 0, 10);
  EXPECT_EQ(sync.window_us(), 12500);
  std::vector<FrameSet> sets;
  for (int i = 0; i < 400; ++i) {
    const int64_t t = i * 25000;
    for (auto& s : sync.Add(Frame(0, t, t + 1000, i), t + 1000)) sets.push_back(std::move(s));
    if (i % 4 == 0) {
      const int64_t t1 = t + 7000;
      for (auto& s : sync.Add(Frame(1, t1, t1 + 1000, i / 4), t1 + 1000)) {
        sets.push_back(std::move(s));
      }
    }
  }
  for (auto& s : sync.Flush()) sets.push_back(std::move(s));
  EXPECT_EQ(sets.size(), 400u);
  EXPECT_EQ(CompleteSets(sets), 100u);
  EXPECT_EQ(sync.window_us(), 12500);
}

TEST(Synchroniser, AFixedWindowIsKept) {
  SynchroniserOptions o;
  o.window_us = 3000;
  Synchroniser sync(2, o);
  sync.MarkLive(0, 0, 10);
  sync.MarkLive(1, 0, 10);
  RunFreeRunning(sync, 10, 40000, 20);
  EXPECT_EQ(sync.window_us(), 3000);
}

TEST(Synchroniser, BoundsPendingSets) {
  SynchroniserOptions o = Options();
  o.max_pending_sets = 4;
  Synchroniser sync(2, o);
  AllLive(sync, 2);
  sync.Add(Frame(1, 0, 0), 0);
  // Camera 1 is live but its frames never come; with no clock advance only the
  // bound releases sets.
  size_t emitted = 0;
  for (int i = 1; i <= 10; ++i) emitted += sync.Add(Frame(0, i * 10000, 1), 1).size();
  EXPECT_LE(sync.pending(), 4u);
  EXPECT_GE(emitted, 6u);
}

// One frame stamped 5 s ahead (a bad agent clock) is emitted; the frames
// after it, on the right clock, must be tracked again at once rather than
// refused as late until the clock reaches the bad stamp.
TEST(Synchroniser, RecoversFromAFrameStampedInTheFuture) {
  Synchroniser sync(2, Options());
  AllLive(sync, 2);
  int64_t now = 0, emitted = 0;
  auto both = [&](int64_t t) {
    now += 10'000;
    emitted += static_cast<int64_t>(sync.Add(Frame(0, t, now), now).size());
    emitted += static_cast<int64_t>(sync.Add(Frame(1, t + 100, now), now).size());
  };
  for (int k = 0; k < 10; ++k) both(k * 10'000);
  EXPECT_EQ(emitted, 10);
  now += 10'000;
  sync.Add(Frame(0, 5'000'000, now), now);  // the bad stamp
  now += 50'000;
  EXPECT_EQ(sync.Poll(now).size(), 1u);  // its wait ran out: emitted alone
  emitted = 0;
  for (int k = 11; k < 21; ++k) both(k * 10'000);
  EXPECT_EQ(emitted, 10);
  EXPECT_EQ(sync.stats().clock_jumps, 1);
  EXPECT_LE(sync.stats().late_frames, 0);
}

}  // namespace
}  // namespace station::server::tracking
