// Tests of the batching sample recorder.
#include "server/sessions/sample_recorder.h"

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <thread>

#include "server/sessions/sqlite_session_store.h"
#include "server/sessions/test_util.h"

namespace station::server::sessions {
namespace {

using std::chrono::steady_clock;

Sample At(int64_t t_us) {
  Sample s;
  s.t_us = t_us;
  s.visible = true;
  s.tip[0] = static_cast<double>(t_us);
  return s;
}

int64_t Started(SessionStore& store) {
  const int64_t ann = store.AddInstructor("ann", "h", 1).value();
  const int64_t id = store.CreateSession("Bob", "", SessionMode::kLive, ann, 1).value();
  STATION_CHECK(store.MarkStarted(id, 2, "", "", "").ok(), "start");
  return id;
}

TEST(SampleRecorder, WritesEverythingOnStop) {
  testing::TempDir dir;
  auto store = std::move(SqliteSessionStore::Open(dir / "s.db")).value();
  const int64_t id = Started(*store);
  SampleRecorder recorder(*store, id);
  for (int i = 0; i < 1000; ++i) ASSERT_TRUE(recorder.Add(At(i)));
  recorder.AddEvent({5, EventKind::kView, "lat"});
  ASSERT_TRUE(recorder.Stop().ok());
  EXPECT_EQ(store->LoadSamples(id).value().size(), 1000u);
  EXPECT_EQ(store->LoadEvents(id).value().size(), 1u);
  const auto stats = recorder.stats();
  EXPECT_EQ(stats.samples_written, 1000);
  EXPECT_EQ(stats.samples_dropped, 0);
  EXPECT_FALSE(recorder.Add(At(2000)));  // stopped
  EXPECT_TRUE(recorder.Stop().ok());     // idempotent
}

// Samples become durable within the flush period, without Stop().
TEST(SampleRecorder, CommitsWithinTheFlushPeriod) {
  testing::TempDir dir;
  auto store = std::move(SqliteSessionStore::Open(dir / "s.db")).value();
  const int64_t id = Started(*store);
  SampleRecorderOptions options;
  options.flush_period_ms = 50;
  SampleRecorder recorder(*store, id, options);
  ASSERT_TRUE(recorder.Add(At(1)));
  const auto t0 = steady_clock::now();
  while (store->LoadSamples(id).value().empty() &&
         steady_clock::now() - t0 < std::chrono::seconds(5)) {
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  const auto waited_ms =
      std::chrono::duration_cast<std::chrono::milliseconds>(steady_clock::now() - t0).count();
  EXPECT_EQ(store->LoadSamples(id).value().size(), 1u);
  // 50 ms period plus the commit; generous for loaded CI machines.
  EXPECT_LT(waited_ms, 200);
  ASSERT_TRUE(recorder.Stop().ok());
}

// One non-finite sample must not take its batch (and every retry) with it.
TEST(SampleRecorder, DropsAndCountsANonFiniteSample) {
  testing::TempDir dir;
  auto store = std::move(SqliteSessionStore::Open(dir / "s.db")).value();
  const int64_t id = Started(*store);
  SampleRecorder recorder(*store, id);
  for (int i = 0; i < 10; ++i) ASSERT_TRUE(recorder.Add(At(i)));
  Sample bad = At(10);
  bad.tip[1] = std::nan("");
  EXPECT_FALSE(recorder.Add(bad));
  Sample infinite = At(11);
  infinite.rotation[2] = INFINITY;
  EXPECT_FALSE(recorder.Add(infinite));
  for (int i = 12; i < 22; ++i) ASSERT_TRUE(recorder.Add(At(i)));
  const auto stopped = recorder.Stop();
  EXPECT_TRUE(stopped.ok()) << stopped.error().message;
  EXPECT_EQ(store->LoadSamples(id).value().size(), 20u);
  const auto stats = recorder.stats();
  EXPECT_EQ(stats.samples_invalid, 2);
  EXPECT_EQ(stats.samples_dropped, 0);
  EXPECT_EQ(stats.write_errors, 0);
}

TEST(SampleRecorder, DropsAndCountsWhenTheQueueIsFull) {
  testing::TempDir dir;
  auto store = std::move(SqliteSessionStore::Open(dir / "s.db")).value();
  const int64_t id = Started(*store);
  SampleRecorderOptions options;
  options.queue_capacity = 10;
  options.flush_period_ms = 100;
  SampleRecorder recorder(*store, id, options);
  int accepted = 0;
  for (int i = 0; i < 50; ++i) accepted += recorder.Add(At(i)) ? 1 : 0;
  // The writer may have taken one batch meanwhile, so at least 10 fit and
  // surely not all 50 did.
  EXPECT_GE(accepted, 10);
  EXPECT_LT(accepted, 50);
  auto stopped = recorder.Stop();
  EXPECT_FALSE(stopped.ok());
  EXPECT_EQ(recorder.stats().samples_dropped, 50 - accepted);
  EXPECT_EQ(static_cast<int>(store->LoadSamples(id).value().size()), accepted);
}

TEST(SampleRecorder, ReportsSamplesItCouldNotWrite) {
  testing::TempDir dir;
  auto store = std::move(SqliteSessionStore::Open(dir / "s.db")).value();
  const int64_t id = Started(*store);
  SampleRecorder recorder(*store, id);
  // The session stops underneath the recorder: the store refuses samples.
  ASSERT_TRUE(store->MarkStopped(id, 3, "{}").ok());
  ASSERT_TRUE(recorder.Add(At(1)));
  auto stopped = recorder.Stop();
  ASSERT_FALSE(stopped.ok());
  EXPECT_NE(stopped.error().message.find("not recording"), std::string::npos)
      << stopped.error().message;
  EXPECT_GE(recorder.stats().write_errors, 1);
  EXPECT_EQ(recorder.stats().samples_dropped, 1);
}

// Throughput with real fsyncs: far above the 120 Hz a station produces.
TEST(SampleRecorder, SustainsHighRates) {
  testing::TempDir dir;
  auto store = std::move(SqliteSessionStore::Open(dir / "s.db")).value();
  const int64_t id = Started(*store);
  constexpr int kSamples = 20000;
  SampleRecorderOptions options;
  options.queue_capacity = kSamples;  // produced in a burst, far faster than real time
  SampleRecorder recorder(*store, id, options);
  const auto t0 = steady_clock::now();
  for (int i = 0; i < kSamples; ++i) {
    // Realistic values: non-integral doubles take their full 8 bytes.
    Sample s = At(1'765'000'000'000'000 + i * 8'333);
    const double t = i * 0.008333;
    s.tip[0] = 271.3 + 40 * std::sin(t);
    s.tip[1] = -18.2 + 40 * std::cos(t);
    s.tip[2] = 31.01 + t;
    s.rotation[0] = std::cos(t / 2);
    s.rotation[1] = 0.01 * std::sin(t / 2);
    s.rotation[2] = 0.02 * std::sin(t / 2);
    s.rotation[3] = std::sin(t / 2);
    s.rms_mm = 0.21 + 0.001 * (i % 7);
    s.cameras = "left,right";
    s.view = "ap";
    ASSERT_TRUE(recorder.Add(std::move(s)));
  }
  ASSERT_TRUE(recorder.Stop().ok());
  const double seconds = std::chrono::duration<double>(steady_clock::now() - t0).count();
  const auto stats = recorder.stats();
  std::printf(
      "recorded %d samples in %.3f s (%.0f samples/s), %lld batches, max commit %.1f ms, "
      "%.0f bytes/sample on disk\n",
      kSamples, seconds, kSamples / seconds, static_cast<long long>(stats.batches),
      static_cast<double>(stats.max_commit_us) * 1e-3,
      static_cast<double>(std::filesystem::file_size(dir / "s.db") +
                          std::filesystem::file_size(dir / "s.db-wal")) /
          kSamples);
  EXPECT_EQ(stats.samples_written, kSamples);
}

TEST(SampleRecorderOptions, Validates) {
  EXPECT_TRUE(SampleRecorderOptions{}.Validate().ok());
  EXPECT_FALSE((SampleRecorderOptions{0, 10}).Validate().ok());
  EXPECT_FALSE((SampleRecorderOptions{500, 10}).Validate().ok());  // would break the 200 ms bound
  EXPECT_FALSE((SampleRecorderOptions{50, 0}).Validate().ok());
}

}  // namespace
}  // namespace station::server::sessions
