// Tests of SqliteSessionStore: the SessionStore contract on SQLite, and its
// own migrations and backup.
#include "server/sessions/sqlite_session_store.h"

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include "core/io/clock.h"
#include "server/sessions/accounts.h"
#include "server/sessions/session_store_contract.h"
#include "server/sessions/test_util.h"

namespace station::server::sessions {
namespace {

std::unique_ptr<SqliteSessionStore> OpenStore(const std::filesystem::path& path) {
  auto store = SqliteSessionStore::Open(path);
  STATION_CHECK(store.ok(), store.ok() ? "" : store.error().message);
  return std::move(store).value();
}

using testing::MakeSample;
using testing::SessionStoreContract;
using testing::StartedSession;

// The contract tests (session_store_contract.cc) on SQLite.
INSTANTIATE_TEST_SUITE_P(Sqlite, SessionStoreContract,
                         ::testing::Values(testing::StoreBackend{
                             "sqlite",
                             [](const std::filesystem::path& dir) -> core::Result<std::string> {
                               return (dir / "station.db").string();
                             },
                             [](const std::string& where, const std::string& station)
                                 -> core::Result<std::unique_ptr<SessionStore>> {
                               SqliteSessionStoreOptions options;
                               options.station_name = station;
                               auto store = SqliteSessionStore::Open(where, options);
                               if (!store.ok()) return store.error();
                               return std::unique_ptr<SessionStore>(std::move(store).value());
                             }}),
                         testing::BackendName);

TEST(SqliteSessionStore, CreatesLatestSchema) {
  testing::TempDir dir;
  auto store = OpenStore(SqliteSessionStore::DefaultPath(dir.path()));
  EXPECT_EQ(store->SchemaVersion().value(), LatestSchemaVersion());
  EXPECT_EQ(store->IntegrityCheck().value(), "ok");
  EXPECT_TRUE(std::filesystem::exists(dir / "station.db"));
}

// A database written by the first release (schema version 1), with data,
// opens and is migrated to the latest schema with the data intact.
TEST(SqliteSessionStore, MigratesFromVersionOne) {
  testing::TempDir dir;
  const auto path = dir / "old.db";
  {
    auto db = Database::Open(path, {});
    ASSERT_TRUE(db.ok());
    ASSERT_TRUE((*db)->Exec(SchemaMigrations()[0]).ok());
    ASSERT_TRUE((*db)->Exec("PRAGMA user_version = 1").ok());
    ASSERT_TRUE((*db)
                    ->Exec("INSERT INTO instructors VALUES (1, 'ann', 'h', 1);"
                           "INSERT INTO trainees VALUES (1, 'Bob', 1);"
                           "INSERT INTO sessions (id, trainee_id, instructor_id, task, created_us,"
                           " started_us, stopped_us, metrics_json)"
                           " VALUES (7, 1, 1, 'old task', 10, 20, 30, '{}');"
                           "INSERT INTO samples VALUES (7, 21, 1, 1, 2, 3, 1, 0, 0, 0, 0.1, 'l');"
                           "INSERT INTO samples VALUES (7, 22, 0, NULL, NULL, NULL, NULL, NULL,"
                           " NULL, NULL, NULL, '');")
                    .ok());
  }
  auto store = OpenStore(path);
  EXPECT_EQ(store->SchemaVersion().value(), LatestSchemaVersion());
  auto s = store->GetSession(7).value();
  ASSERT_TRUE(s.has_value());
  EXPECT_EQ(s->task, "old task");
  EXPECT_EQ(s->mode, SessionMode::kLive);                    // the default of version 2
  EXPECT_EQ(s->sample_count, 2);                             // back-filled by the migration
  EXPECT_TRUE(store->FindInstructor("ann").value()->admin);  // the oldest account (version 5)
  auto samples = store->LoadSamples(7).value();
  ASSERT_EQ(samples.size(), 2u);
  EXPECT_EQ(samples[0].tip[2], 3.0);
  EXPECT_EQ(samples[0].view, "");
  // The tables of later versions work.
  ASSERT_TRUE(store->AddToken({"t", 1, 1, 2}).ok());
  EXPECT_EQ(store->IntegrityCheck().value(), "ok");
  // Reopening an up-to-date database changes nothing.
  store.reset();
  store = OpenStore(path);
  EXPECT_EQ(store->GetSession(7).value()->sample_count, 2);
}

TEST(SqliteSessionStore, RefusesNewerSchema) {
  testing::TempDir dir;
  const auto path = dir / "new.db";
  {
    auto db = Database::Open(path, {});
    ASSERT_TRUE(db.ok());
    ASSERT_TRUE((*db)->Exec("PRAGMA user_version = 999").ok());
  }
  auto store = SqliteSessionStore::Open(path);
  ASSERT_FALSE(store.ok());
  EXPECT_NE(store.error().message.find("newer than this build"), std::string::npos);
}

TEST(SqliteSessionStore, FailedMigrationLeavesDatabaseUntouched) {
  testing::TempDir dir;
  const auto path = dir / "clash.db";
  {
    auto db = Database::Open(path, {});
    ASSERT_TRUE(db.ok());
    ASSERT_TRUE((*db)->Exec(SchemaMigrations()[0]).ok());
    // A table the version-2 migration wants to create already exists.
    ASSERT_TRUE((*db)->Exec("CREATE TABLE events (x); PRAGMA user_version = 1").ok());
  }
  auto store = SqliteSessionStore::Open(path);
  ASSERT_FALSE(store.ok());
  EXPECT_NE(store.error().message.find("migration to version 2"), std::string::npos);
  auto db = Database::Open(path, {});
  ASSERT_TRUE(db.ok());
  EXPECT_EQ((*db)->QueryInt("PRAGMA user_version").value(), 1);
  // The version-2 column was not added: the transaction rolled back.
  EXPECT_FALSE((*db)->Prepare("SELECT mode FROM sessions").ok());
}

// The station's file is copied while a store has it open; the copy opens
// with everything committed before the backup.
TEST(SqliteSessionStore, BackupCopiesTheOpenDatabase) {
  testing::TempDir dir;
  SqliteSessionStoreOptions options;
  options.station_name = "bay-3";
  auto store = std::move(SqliteSessionStore::Open(dir / "station.db", options)).value();
  const int64_t id = StartedSession(*store);
  ASSERT_TRUE(
      store->Append(id, std::vector<Sample>{MakeSample(30, 1), MakeSample(31, 2)}, {}).ok());
  std::filesystem::create_directories(dir / "copies");
  {
    std::ofstream stale(dir / "copies" / "b.db");
    stale << "not a database";  // replaced, not appended to
  }
  ASSERT_TRUE(store->Backup(dir / "copies" / "b.db").ok());
  ASSERT_TRUE(store->Append(id, std::vector<Sample>{MakeSample(32, 3)}, {}).ok());  // after
  auto copy = OpenStore(dir / "copies" / "b.db");
  EXPECT_EQ(copy->IntegrityCheck().value(), "ok");
  EXPECT_EQ(copy->LoadSamples(id).value().size(), 2u);
  EXPECT_EQ(copy->GetSession(id).value()->station, "bay-3");
  auto bad = store->Backup(dir / "no-such-folder" / "b.db");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.error().message.find("no-such-folder"), std::string::npos);
}

// A version-3 database (before stations) gains the station column empty,
// no losses and no removed accounts.
TEST(SqliteSessionStore, MigratesFromVersionThreeToStations) {
  testing::TempDir dir;
  const auto path = dir / "v3.db";
  {
    auto db = Database::Open(path, {});
    ASSERT_TRUE(db.ok());
    for (int v = 0; v < 3; ++v) ASSERT_TRUE((*db)->Exec(SchemaMigrations()[v]).ok());
    ASSERT_TRUE((*db)
                    ->Exec("PRAGMA user_version = 3;"
                           "INSERT INTO instructors VALUES (1, 'ann', 'h', 1);"
                           "INSERT INTO trainees VALUES (1, 'Bob', 1);"
                           "INSERT INTO sessions (id, trainee_id, instructor_id, task, created_us)"
                           " VALUES (4, 1, 1, 't', 10);")
                    .ok());
  }
  auto store = OpenStore(path);
  auto s = store->GetSession(4).value();
  ASSERT_TRUE(s.has_value());
  EXPECT_EQ(s->station, "");
  EXPECT_EQ(s->samples_lost, 0);
  EXPECT_TRUE(store->FindInstructor("ann").value().has_value());
  EXPECT_EQ(store->ListSessions(SessionFilter{""}).value().size(), 1u);
}

}  // namespace
}  // namespace station::server::sessions
