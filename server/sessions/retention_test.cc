// Tests of the retention pass and its thread.
#include "server/sessions/retention.h"

#include <gtest/gtest.h>

#include <chrono>
#include <thread>

#include "server/sessions/session_store_contract.h"
#include "server/sessions/sqlite_session_store.h"

namespace station::server::sessions {
namespace {

constexpr int64_t kDayUs = int64_t{86400} * 1000 * 1000;

// Two stopped sessions, 10 and 2 days old at `now`.
struct Fixture {
  testing::TempDir dir;
  std::unique_ptr<SqliteSessionStore> store =
      std::move(SqliteSessionStore::Open(dir / "station.db")).value();
  int64_t now = 100 * kDayUs;
  int64_t old_id = 0, recent_id = 0;
  Fixture() {
    for (int64_t* id : {&old_id, &recent_id}) {
      *id = testing::StartedSession(*store);
      STATION_CHECK(store->Append(*id, std::vector<Sample>{testing::MakeSample(30, 1)}, {}).ok(),
                    "append");
    }
    STATION_CHECK(store->MarkStopped(old_id, now - 10 * kDayUs, "{}").ok(), "stop");
    STATION_CHECK(store->MarkStopped(recent_id, now - 2 * kDayUs, "{}").ok(), "stop");
  }
};

TEST(PurgeOldSamples, DeletesOnlySessionsOlderThanTheLimit) {
  Fixture f;
  EXPECT_EQ(PurgeOldSamples(*f.store, 30, f.now).value(), 0);
  EXPECT_EQ(PurgeOldSamples(*f.store, 7, f.now).value(), 1);
  EXPECT_TRUE(f.store->LoadSamples(f.old_id).value().empty());
  EXPECT_EQ(f.store->LoadSamples(f.recent_id).value().size(), 1u);
  EXPECT_EQ(f.store->GetSession(f.old_id).value()->sample_count, 1);  // metrics side stays
}

TEST(RetentionJob, PurgesAtStartAndDoesNothingWhenOff) {
  Fixture f;
  {
    RetentionJob off(*f.store, RetentionOptions{0}, [&] { return f.now; });
  }
  EXPECT_EQ(f.store->LoadSamples(f.old_id).value().size(), 1u);
  {
    RetentionJob on(*f.store, RetentionOptions{7, 10}, [&] { return f.now; });
    for (int i = 0; i < 200 && !f.store->GetSession(f.old_id).value()->samples_purged_us; ++i)
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_EQ(f.store->GetSession(f.old_id).value()->samples_purged_us, f.now);
  EXPECT_FALSE(f.store->GetSession(f.recent_id).value()->samples_purged_us.has_value());
}

TEST(RetentionOptions, RefusesBadValues) {
  EXPECT_TRUE(RetentionOptions{}.Validate().ok());
  EXPECT_FALSE(RetentionOptions{-1}.Validate().ok());
  EXPECT_FALSE((RetentionOptions{1, 0}.Validate().ok()));
}

}  // namespace
}  // namespace station::server::sessions
