// Tests of SqliteSessionStore: records, migrations, concurrency and crash
// safety (a kill -9 of a recording process).
#include "server/sessions/sqlite_session_store.h"

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <thread>
#include <vector>

#include "core/io/clock.h"
#include "server/sessions/accounts.h"
#include "server/sessions/test_util.h"

namespace station::server::sessions {
namespace {

std::unique_ptr<SqliteSessionStore> OpenStore(const std::filesystem::path& path) {
  auto store = SqliteSessionStore::Open(path);
  STATION_CHECK(store.ok(), store.ok() ? "" : store.error().message);
  return std::move(store).value();
}

Sample MakeSample(int64_t t_us, double x) {
  Sample s;
  s.t_us = t_us;
  s.visible = true;
  s.tip[0] = x;
  s.tip[1] = 2 * x;
  s.tip[2] = -x;
  s.rotation[0] = 1;
  s.rms_mm = 0.25;
  s.cameras = "left,right";
  s.view = "ap";
  return s;
}

// A store with instructor "ann" and one started session; returns its id.
int64_t StartedSession(SessionStore& store, const std::string& trainee = "Bob") {
  auto instructor = store.FindInstructor("ann").value();
  int64_t instructor_id = 0;
  if (instructor) {
    instructor_id = instructor->id;
  } else {
    instructor_id = store.AddInstructor("ann", "hash", 1).value();
  }
  const int64_t id =
      store.CreateSession(trainee, "drill", SessionMode::kLive, instructor_id, 10).value();
  STATION_CHECK(store.MarkStarted(id, 20, R"({"card":1})", "", "ap").ok(), "start");
  return id;
}

TEST(SqliteSessionStore, CreatesLatestSchema) {
  testing::TempDir dir;
  auto store = OpenStore(SqliteSessionStore::DefaultPath(dir.path()));
  EXPECT_EQ(store->SchemaVersion().value(), LatestSchemaVersion());
  EXPECT_EQ(store->IntegrityCheck().value(), "ok");
  EXPECT_TRUE(std::filesystem::exists(dir / "station.db"));
}

TEST(SqliteSessionStore, StoresInstructorsAndRefusesDuplicates) {
  testing::TempDir dir;
  auto store = OpenStore(dir / "s.db");
  auto id = store->AddInstructor("ann", "h1", 5);
  ASSERT_TRUE(id.ok());
  auto again = store->AddInstructor("ann", "h2", 6);
  ASSERT_FALSE(again.ok());
  EXPECT_NE(again.error().message.find("already exists"), std::string::npos);
  auto found = store->FindInstructor("ann").value();
  ASSERT_TRUE(found.has_value());
  EXPECT_EQ(found->password_hash, "h1");
  EXPECT_EQ(store->FindInstructorById(*id).value()->name, "ann");
  EXPECT_FALSE(store->FindInstructor("nobody").value().has_value());
  ASSERT_TRUE(store->UpdatePasswordHash(*id, "h3").ok());
  EXPECT_EQ(store->FindInstructor("ann").value()->password_hash, "h3");
  EXPECT_FALSE(store->UpdatePasswordHash(9999, "x").ok());
}

TEST(SqliteSessionStore, SessionLifecycleAndStateChecks) {
  testing::TempDir dir;
  auto store = OpenStore(dir / "s.db");
  const int64_t ann = store->AddInstructor("ann", "h", 1).value();
  const std::string trainee = "Zoë \"Z\" O'Neil, 李";
  const int64_t id =
      store->CreateSession(trainee, "knee", SessionMode::kRealistic, ann, 10).value();
  // Stop before start and samples before start are refused.
  EXPECT_FALSE(store->MarkStopped(id, 30, "{}").ok());
  EXPECT_FALSE(store->Append(id, std::vector<Sample>{MakeSample(1, 1)}, {}).ok());
  ASSERT_TRUE(store->MarkStarted(id, 20, "{\"c\":1}", "{\"r\":2}", "lat").ok());
  EXPECT_FALSE(store->MarkStarted(id, 21, "", "", "").ok());
  ASSERT_TRUE(store
                  ->Append(id, std::vector<Sample>{MakeSample(25, 1), MakeSample(26, 2)},
                           std::vector<Event>{{25, EventKind::kShot, "lat"}})
                  .ok());
  ASSERT_TRUE(store->MarkStopped(id, 30, "{\"m\":3}").ok());
  EXPECT_FALSE(store->Append(id, std::vector<Sample>{MakeSample(31, 1)}, {}).ok());
  auto s = store->GetSession(id).value();
  ASSERT_TRUE(s.has_value());
  EXPECT_EQ(s->trainee, trainee);
  EXPECT_EQ(s->task, "knee");
  EXPECT_EQ(s->mode, SessionMode::kRealistic);
  EXPECT_EQ(s->instructor, "ann");
  EXPECT_EQ(s->started_us, 20);
  EXPECT_EQ(s->stopped_us, 30);
  EXPECT_EQ(s->calibration_json, "{\"c\":1}");
  EXPECT_EQ(s->registration_json, "{\"r\":2}");
  EXPECT_EQ(s->initial_view, "lat");
  EXPECT_EQ(s->metrics_json, "{\"m\":3}");
  EXPECT_EQ(s->sample_count, 2);
  auto samples = store->LoadSamples(id).value();
  ASSERT_EQ(samples.size(), 2u);
  EXPECT_EQ(samples[1].tip[1], 4.0);
  EXPECT_EQ(samples[1].cameras, "left,right");
  auto events = store->LoadEvents(id).value();
  ASSERT_EQ(events.size(), 1u);
  EXPECT_EQ(events[0].kind, EventKind::kShot);
  // The same trainee name reuses the trainee.
  const int64_t id2 = store->CreateSession(trainee, "hip", SessionMode::kLive, ann, 40).value();
  EXPECT_EQ(store->GetSession(id2).value()->trainee_id, s->trainee_id);
  auto list = store->ListSessions().value();
  ASSERT_EQ(list.size(), 2u);
  EXPECT_EQ(list[0].id, id2);  // newest first
  EXPECT_FALSE(store->GetSession(12345).value().has_value());
}

TEST(SqliteSessionStore, AppendIsAllOrNothing) {
  testing::TempDir dir;
  auto store = OpenStore(dir / "s.db");
  const int64_t id = StartedSession(*store);
  Sample bad = MakeSample(30, 1);
  bad.tip[2] = std::nan("");
  auto status = store->Append(id, std::vector<Sample>{MakeSample(29, 1), bad}, {});
  ASSERT_FALSE(status.ok());
  EXPECT_NE(status.error().message.find("not finite"), std::string::npos);
  EXPECT_TRUE(store->LoadSamples(id).value().empty());
  EXPECT_EQ(store->GetSession(id).value()->sample_count, 0);
}

TEST(SqliteSessionStore, InvisibleSamplesKeepNoPose) {
  testing::TempDir dir;
  auto store = OpenStore(dir / "s.db");
  const int64_t id = StartedSession(*store);
  Sample hidden;
  hidden.t_us = 50;
  hidden.visible = false;
  ASSERT_TRUE(store->Append(id, std::vector<Sample>{hidden}, {}).ok());
  auto samples = store->LoadSamples(id).value();
  ASSERT_EQ(samples.size(), 1u);
  EXPECT_FALSE(samples[0].visible);
}

TEST(SqliteSessionStore, TokensExpireAndArePruned) {
  testing::TempDir dir;
  auto store = OpenStore(dir / "s.db");
  const int64_t ann = store->AddInstructor("ann", "h", 1).value();
  ASSERT_TRUE(store->AddToken({"aa", ann, 1, 100}).ok());
  ASSERT_TRUE(store->AddToken({"bb", ann, 1, 300}).ok());
  EXPECT_EQ(store->FindToken("aa").value()->expires_us, 100);
  ASSERT_TRUE(store->DeleteExpiredTokens(200).ok());
  EXPECT_FALSE(store->FindToken("aa").value().has_value());
  EXPECT_TRUE(store->FindToken("bb").value().has_value());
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
  EXPECT_EQ(s->mode, SessionMode::kLive);  // the default of version 2
  EXPECT_EQ(s->sample_count, 2);           // back-filled by the migration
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

// Readers see committed batches while a writer appends, without errors.
TEST(SqliteSessionStore, ConcurrentReadersWhileWriting) {
  testing::TempDir dir;
  auto store = OpenStore(dir / "s.db");
  const int64_t id = StartedSession(*store);
  constexpr int kBatches = 100, kPerBatch = 20;
  std::atomic<bool> done{false};
  std::atomic<int> read_errors{0}, reads{0};
  std::vector<std::thread> readers;
  for (int r = 0; r < 3; ++r) {
    readers.emplace_back([&] {
      size_t last = 0;
      while (!done) {
        auto samples = store->LoadSamples(id);
        auto list = store->ListSessions();
        if (!samples.ok() || !list.ok()) {
          ++read_errors;
          continue;
        }
        // Whole batches only, never fewer than before.
        if (samples->size() % kPerBatch != 0 || samples->size() < last) ++read_errors;
        last = samples->size();
        ++reads;
      }
    });
  }
  for (int b = 0; b < kBatches; ++b) {
    std::vector<Sample> batch;
    for (int k = 0; k < kPerBatch; ++k) batch.push_back(MakeSample(100 + b * kPerBatch + k, k));
    ASSERT_TRUE(store->Append(id, batch, {}).ok());
  }
  done = true;
  for (auto& t : readers) t.join();
  EXPECT_EQ(read_errors.load(), 0);
  EXPECT_GT(reads.load(), 0);
  EXPECT_EQ(store->LoadSamples(id).value().size(), size_t{kBatches * kPerBatch});
}

std::filesystem::path HelperPath() {
  const char* bin = std::getenv("STATION_BINARY_DIR");
  return std::filesystem::path(bin ? bin : ".") / "tests" / "sessions_recording_helper";
}

// A process recording at 120 Hz is killed with SIGKILL: the database is
// sound and holds every sample up to at most 200 ms before the kill.
TEST(SqliteSessionStore, KillDashNineLosesAtMost200Ms) {
  const auto helper = HelperPath();
  ASSERT_TRUE(std::filesystem::exists(helper)) << helper;
  testing::TempDir dir;
  const auto path = dir / "station.db";
  int64_t id = 0;
  {
    auto store = OpenStore(path);
    id = StartedSession(*store);
  }
  int out[2];
  ASSERT_EQ(pipe(out), 0);
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    dup2(out[1], STDOUT_FILENO);
    close(out[0]);
    close(out[1]);
    const std::string id_text = std::to_string(id);
    execl(helper.c_str(), helper.c_str(), path.c_str(), id_text.c_str(), "120",
          static_cast<char*>(nullptr));
    _exit(127);
  }
  close(out[1]);
  FILE* from_child = fdopen(out[0], "r");
  long long t_first_us = 0, period_us = 0;
  const int fields = std::fscanf(from_child, "ready %lld %lld", &t_first_us, &period_us);
  if (fields != 2) {
    kill(pid, SIGKILL);
    waitpid(pid, nullptr, 0);
    FAIL() << "helper did not start";
  }
  // Record for a while, then kill without warning.
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  const int64_t kill_us = core::SystemNowUs();
  ASSERT_EQ(kill(pid, SIGKILL), 0);
  int wstatus = 0;
  waitpid(pid, &wstatus, 0);
  fclose(from_child);
  ASSERT_TRUE(WIFSIGNALED(wstatus) && WTERMSIG(wstatus) == SIGKILL) << "helper exited early";

  auto store = OpenStore(path);
  EXPECT_EQ(store->IntegrityCheck().value(), "ok");
  auto samples = store->LoadSamples(id).value();
  ASSERT_FALSE(samples.empty());
  const int64_t last_us = samples.back().t_us;
  const double lost_ms = static_cast<double>(kill_us - last_us) * 1e-3;
  std::printf("kill -9 after %.0f ms of recording: %zu samples kept, last %.1f ms before kill\n",
              static_cast<double>(kill_us - t_first_us) * 1e-3, samples.size(), lost_ms);
  EXPECT_LE(lost_ms, 200.0);
  // No holes: every sample up to the last one committed is there.
  EXPECT_EQ(static_cast<int64_t>(samples.size()), (last_us - t_first_us) / period_us + 1);
  EXPECT_GE(static_cast<double>(samples.size()),
            (static_cast<double>(kill_us - t_first_us) * 1e-3 - 200.0) * 0.120);
  EXPECT_EQ(store->GetSession(id).value()->sample_count, static_cast<int64_t>(samples.size()));
}

}  // namespace
}  // namespace station::server::sessions
