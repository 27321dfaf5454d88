// The tests every SessionStore passes; instantiated per store by each test
// binary (INSTANTIATE_TEST_SUITE_P with its StoreBackend).
#include "server/sessions/session_store_contract.h"

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <cmath>
#include <cstdio>
#include <limits>
#include <thread>
#include <vector>

#include "core/check.h"
#include "core/io/clock.h"

namespace station::server::sessions::testing {

void SessionStoreContract::SetUp() {
  if (const std::string why = GetParam().unavailable(); !why.empty()) {
    GTEST_SKIP() << "\n*** SKIPPED: the " << GetParam().name << " store cannot run here: " << why
                 << " ***\n";
  }
  auto fresh = GetParam().fresh(dir_.path());
  ASSERT_TRUE(fresh.ok()) << fresh.error().message;
  where_ = *fresh;
}

std::unique_ptr<SessionStore> SessionStoreContract::Open(const std::string& station) {
  auto store = GetParam().open(where_, station);
  STATION_CHECK(store.ok(), store.ok() ? "" : store.error().message);
  return std::move(store).value();
}

std::string BackendName(const ::testing::TestParamInfo<StoreBackend>& info) {
  return info.param.name;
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

int64_t StartedSession(SessionStore& store, const std::string& trainee) {
  auto instructor = store.FindInstructor("ann").value();
  const int64_t instructor_id =
      instructor ? instructor->id : store.AddInstructor("ann", "hash", 1).value();
  const int64_t id =
      store.CreateSession(trainee, "drill", SessionMode::kLive, instructor_id, 10).value();
  STATION_CHECK(store.MarkStarted(id, 20, R"({"card":1})", "", "ap").ok(), "start");
  return id;
}

namespace {

TEST_P(SessionStoreContract, StoresInstructorsAndRefusesDuplicates) {
  auto store = Open();
  auto id = store->AddInstructor("ann", "h1", 5);
  ASSERT_TRUE(id.ok()) << id.error().message;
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

TEST_P(SessionStoreContract, ListsAndRemovesInstructorsKeepingTheirSessions) {
  auto store = Open();
  const int64_t ann = store->AddInstructor("ann", "ha", 1).value();  // the admin
  const int64_t zed = store->AddInstructor("zed", "hz", 2).value();
  ASSERT_TRUE(store->AddToken({"tok", zed, 1, 1000}).ok());
  const int64_t session = store->CreateSession("Bob", "drill", SessionMode::kLive, zed, 10).value();
  auto list = store->ListInstructors().value();
  ASSERT_EQ(list.size(), 2u);
  EXPECT_EQ(list[0].name, "ann");  // name order
  EXPECT_EQ(list[1].name, "zed");
  ASSERT_TRUE(store->RemoveInstructor(zed, 50).ok());
  EXPECT_FALSE(store->RemoveInstructor(zed, 51).ok());  // already gone
  EXPECT_EQ(store->ListInstructors().value().size(), 1u);
  EXPECT_FALSE(store->FindInstructor("zed").value().has_value());
  EXPECT_FALSE(store->FindInstructorById(zed).value().has_value());
  EXPECT_FALSE(store->FindToken("tok").value().has_value());  // logins end
  EXPECT_FALSE(store->UpdatePasswordHash(zed, "x").ok());
  EXPECT_EQ(store->GetSession(session).value()->instructor, "zed");  // the record stays
  // The name can be given again: the account comes back with the new hash.
  auto back = store->AddInstructor("zed", "hz2", 60);
  ASSERT_TRUE(back.ok()) << back.error().message;
  EXPECT_EQ(*back, zed);
  EXPECT_EQ(store->FindInstructor("zed").value()->password_hash, "hz2");
  EXPECT_TRUE(store->FindInstructorById(ann).value().has_value());
}

TEST_P(SessionStoreContract, SessionLifecycleAndStateChecks) {
  auto store = Open("bay-7");
  const int64_t ann = store->AddInstructor("ann", "h", 1).value();
  const std::string trainee = "Zoë \"Z\" O'Neil, {李} \\ NULL";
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
  EXPECT_EQ(s->station, "bay-7");
  EXPECT_EQ(s->started_us, 20);
  EXPECT_EQ(s->stopped_us, 30);
  EXPECT_EQ(s->calibration_json, "{\"c\":1}");
  EXPECT_EQ(s->registration_json, "{\"r\":2}");
  EXPECT_EQ(s->initial_view, "lat");
  EXPECT_EQ(s->metrics_json, "{\"m\":3}");
  EXPECT_EQ(s->sample_count, 2);
  EXPECT_EQ(s->samples_lost, 0);
  EXPECT_FALSE(s->samples_purged_us.has_value());
  auto samples = store->LoadSamples(id).value();
  ASSERT_EQ(samples.size(), 2u);
  EXPECT_EQ(samples[1].tip[1], 4.0);
  EXPECT_EQ(samples[1].cameras, "left,right");
  auto events = store->LoadEvents(id).value();
  ASSERT_EQ(events.size(), 1u);
  EXPECT_EQ(events[0].kind, EventKind::kShot);
  EXPECT_EQ(events[0].view, "lat");
  // The same trainee name reuses the trainee.
  const int64_t id2 = store->CreateSession(trainee, "hip", SessionMode::kLive, ann, 40).value();
  EXPECT_EQ(store->GetSession(id2).value()->trainee_id, s->trainee_id);
  auto list = store->ListSessions().value();
  ASSERT_EQ(list.size(), 2u);
  EXPECT_EQ(list[0].id, id2);  // newest first
  EXPECT_FALSE(store->GetSession(12345).value().has_value());
}

// Target views are stored with the session, before and while it records,
// and survive reopening the store (a server restart); a stopped session's
// are fixed (they were scored).
TEST_P(SessionStoreContract, KeepsTargetViewsUntilTheStop) {
  const std::string first = R"([{"name":"true AP","orbital":0,"angular":0,"tolerance_deg":5}])";
  const std::string second = R"([{"name":"true AP","orbital":0,"angular":0,"tolerance_deg":5},)"
                             R"({"name":"Dunn 45","orbital":45,"angular":-10,"tolerance_deg":3}])";
  int64_t id = 0;
  {
    auto store = Open();
    const int64_t ann = store->AddInstructor("ann", "h", 1).value();
    id = store->CreateSession("Bob", "hip", SessionMode::kLive, ann, 10).value();
    EXPECT_EQ(store->GetSession(id).value()->target_views_json, "");
    ASSERT_TRUE(store->SetTargetViews(id, first).ok());
    ASSERT_TRUE(store->MarkStarted(id, 20, "", "", "ap").ok());
    ASSERT_TRUE(store->SetTargetViews(id, second).ok());
  }
  auto reopened = Open();
  auto s = reopened->GetSession(id).value();
  ASSERT_TRUE(s.has_value());
  EXPECT_EQ(s->target_views_json, second);
  EXPECT_EQ(reopened->ListSessions().value().at(0).target_views_json, second);
  ASSERT_TRUE(reopened->MarkStopped(id, 30, "{}").ok());
  auto refused = reopened->SetTargetViews(id, first);
  ASSERT_FALSE(refused.ok());
  EXPECT_NE(refused.error().message.find("already stopped"), std::string::npos);
  EXPECT_EQ(reopened->GetSession(id).value()->target_views_json, second);
  EXPECT_FALSE(reopened->SetTargetViews(12345, first).ok());
}

// Poses come back bit for bit (the PostgreSQL store sends them as text),
// in order even when two share a timestamp, with odd texts intact.
TEST_P(SessionStoreContract, SamplesRoundTripExactlyAndInOrder) {
  auto store = Open();
  const int64_t id = StartedSession(*store);
  std::vector<Sample> batch;
  for (int k = 0; k < 300; ++k) {
    Sample s = MakeSample(1000 + k / 2, 0.1 * k + 1e-13);  // pairs share t_us
    s.rotation[1] = std::nextafter(1.0 / 3.0, 1.0) * k;
    s.rms_mm = std::numeric_limits<double>::denorm_min() * k;
    s.cameras = k % 2 ? "" : "a,\"b\"\\c";
    s.view = "v" + std::to_string(k);
    batch.push_back(s);
  }
  ASSERT_TRUE(store->Append(id, std::span(batch).first(100), {}).ok());
  ASSERT_TRUE(store->Append(id, std::span(batch).subspan(100), {}).ok());
  auto back = store->LoadSamples(id).value();
  ASSERT_EQ(back.size(), batch.size());
  for (size_t k = 0; k < batch.size(); ++k) {
    SCOPED_TRACE(k);
    EXPECT_EQ(back[k].t_us, batch[k].t_us);
    EXPECT_EQ(back[k].view, batch[k].view);  // arrival order among equal t_us
    EXPECT_EQ(back[k].cameras, batch[k].cameras);
    for (int i = 0; i < 3; ++i) EXPECT_EQ(back[k].tip[i], batch[k].tip[i]);
    for (int i = 0; i < 4; ++i) EXPECT_EQ(back[k].rotation[i], batch[k].rotation[i]);
    EXPECT_EQ(back[k].rms_mm, batch[k].rms_mm);
  }
  EXPECT_EQ(store->GetSession(id).value()->sample_count, 300);
}

TEST_P(SessionStoreContract, AppendIsAllOrNothing) {
  auto store = Open();
  const int64_t id = StartedSession(*store);
  Sample bad = MakeSample(30, 1);
  bad.tip[2] = std::nan("");
  auto status = store->Append(id, std::vector<Sample>{MakeSample(29, 1), bad}, {});
  ASSERT_FALSE(status.ok());
  EXPECT_NE(status.error().message.find("not finite"), std::string::npos);
  EXPECT_TRUE(store->LoadSamples(id).value().empty());
  EXPECT_EQ(store->GetSession(id).value()->sample_count, 0);
  // An unknown session takes nothing either.
  EXPECT_FALSE(store->Append(id + 100, std::vector<Sample>{MakeSample(1, 1)}, {}).ok());
}

TEST_P(SessionStoreContract, InvisibleSamplesKeepNoPose) {
  auto store = Open();
  const int64_t id = StartedSession(*store);
  Sample hidden;
  hidden.t_us = 50;
  hidden.visible = false;
  hidden.tip[0] = 5;  // meaningless when not visible: not stored
  ASSERT_TRUE(store->Append(id, std::vector<Sample>{hidden}, {}).ok());
  auto samples = store->LoadSamples(id).value();
  ASSERT_EQ(samples.size(), 1u);
  EXPECT_FALSE(samples[0].visible);
  EXPECT_EQ(samples[0].tip[0], 0.0);
}

TEST_P(SessionStoreContract, TokensExpireAndArePruned) {
  auto store = Open();
  const int64_t ann = store->AddInstructor("ann", "h", 1).value();
  ASSERT_TRUE(store->AddToken({"aa", ann, 1, 100}).ok());
  ASSERT_TRUE(store->AddToken({"bb", ann, 1, 300}).ok());
  EXPECT_FALSE(store->AddToken({"bb", ann, 2, 400}).ok());  // a hash is unique
  EXPECT_EQ(store->FindToken("aa").value()->expires_us, 100);
  ASSERT_TRUE(store->DeleteExpiredTokens(200).ok());
  EXPECT_FALSE(store->FindToken("aa").value().has_value());
  EXPECT_TRUE(store->FindToken("bb").value().has_value());
}

// POST /api/logout: one token goes, the instructor's others stay.
TEST_P(SessionStoreContract, DeleteTokenRevokesThatTokenOnly) {
  auto store = Open();
  const int64_t ann = store->AddInstructor("ann", "h", 1).value();
  ASSERT_TRUE(store->AddToken({"aa", ann, 1, 1000}).ok());
  ASSERT_TRUE(store->AddToken({"bb", ann, 1, 1000}).ok());
  ASSERT_TRUE(store->DeleteToken("aa").ok());
  EXPECT_FALSE(store->FindToken("aa").value().has_value());
  EXPECT_TRUE(store->FindToken("bb").value().has_value());
  EXPECT_TRUE(store->DeleteToken("never-issued").ok());
}

// Two stations share one database: instructors and trainees are common,
// each session carries its station, and the filter keeps them apart.
TEST_P(SessionStoreContract, StationsShareOneDatabaseAndStayApart) {
  auto bay1 = Open("bay-1");
  auto bay2 = Open("bay-2");
  const int64_t one = StartedSession(*bay1, "Bob");
  const int64_t two = StartedSession(*bay2, "Bob");  // same instructor and trainee
  ASSERT_TRUE(bay1->Append(one, std::vector<Sample>{MakeSample(100, 1)}, {}).ok());
  ASSERT_TRUE(
      bay2->Append(two, std::vector<Sample>{MakeSample(100, 2), MakeSample(101, 3)}, {}).ok());
  EXPECT_EQ(bay1->GetSession(two).value()->station, "bay-2");  // any station reviews any
  EXPECT_EQ(bay1->GetSession(one).value()->trainee_id, bay2->GetSession(two).value()->trainee_id);
  auto only2 = bay1->ListSessions(SessionFilter{"bay-2"}).value();
  ASSERT_EQ(only2.size(), 1u);
  EXPECT_EQ(only2[0].id, two);
  EXPECT_EQ(bay2->ListSessions().value().size(), 2u);
  EXPECT_TRUE(bay2->ListSessions(SessionFilter{"bay-9"}).value().empty());
  EXPECT_EQ(bay2->LoadSamples(one).value().size(), 1u);
  EXPECT_EQ(bay1->LoadSamples(two).value()[1].tip[0], 3.0);
}

TEST_P(SessionStoreContract, CountsLostSamplesOnTheSession) {
  auto store = Open();
  const int64_t id = StartedSession(*store);
  ASSERT_TRUE(store->AddSamplesLost(id, 7).ok());
  ASSERT_TRUE(store->AddSamplesLost(id, 5).ok());
  EXPECT_EQ(store->GetSession(id).value()->samples_lost, 12);
  EXPECT_FALSE(store->AddSamplesLost(id + 100, 1).ok());
}

// Retention deletes old sessions' samples and events, keeps the sessions
// with their metrics and counts, and leaves recent or running ones alone.
TEST_P(SessionStoreContract, PurgeKeepsMetricsOfOldSessions) {
  auto store = Open();
  const int64_t old_id = StartedSession(*store, "Old");
  const int64_t new_id = StartedSession(*store, "New");
  const int64_t running = StartedSession(*store, "Running");
  for (int64_t id : {old_id, new_id, running}) {
    ASSERT_TRUE(store
                    ->Append(id, std::vector<Sample>{MakeSample(30, 1), MakeSample(31, 2)},
                             std::vector<Event>{{30, EventKind::kView, "lat"}})
                    .ok());
  }
  ASSERT_TRUE(store->MarkStopped(old_id, 1000, R"({"path_mm":5})").ok());
  ASSERT_TRUE(store->MarkStopped(new_id, 5000, R"({"path_mm":6})").ok());
  EXPECT_EQ(store->PurgeSamples(2000, 9000).value(), 1);
  EXPECT_EQ(store->PurgeSamples(2000, 9001).value(), 0);  // already purged
  auto old_session = store->GetSession(old_id).value();
  EXPECT_EQ(old_session->metrics_json, R"({"path_mm":5})");
  EXPECT_EQ(old_session->sample_count, 2);
  EXPECT_EQ(old_session->samples_purged_us, 9000);
  EXPECT_TRUE(store->LoadSamples(old_id).value().empty());
  EXPECT_TRUE(store->LoadEvents(old_id).value().empty());
  EXPECT_EQ(store->LoadSamples(new_id).value().size(), 2u);
  EXPECT_EQ(store->LoadEvents(new_id).value().size(), 1u);
  EXPECT_EQ(store->LoadSamples(running).value().size(), 2u);
  EXPECT_FALSE(store->GetSession(new_id).value()->samples_purged_us.has_value());
}

// Readers see committed batches while a writer appends, without errors.
TEST_P(SessionStoreContract, ConcurrentReadersWhileWriting) {
  auto store = Open();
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

// A process recording at 120 Hz is killed with SIGKILL: the database holds
// every sample up to at most 200 ms before the kill, without holes.
TEST_P(SessionStoreContract, KillDashNineLosesAtMost200Ms) {
  const auto helper = HelperPath();
  ASSERT_TRUE(std::filesystem::exists(helper)) << helper;
  int64_t id = 0;
  {
    auto store = Open();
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
    execl(helper.c_str(), helper.c_str(), where().c_str(), id_text.c_str(), "120",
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

  auto store = Open();
  auto samples = store->LoadSamples(id).value();
  ASSERT_FALSE(samples.empty());
  const int64_t last_us = samples.back().t_us;
  const double lost_ms = static_cast<double>(kill_us - last_us) * 1e-3;
  std::printf(
      "%s: kill -9 after %.0f ms of recording: %zu samples kept, last %.1f ms before kill\n",
      GetParam().name.c_str(), static_cast<double>(kill_us - t_first_us) * 1e-3, samples.size(),
      lost_ms);
  EXPECT_LE(lost_ms, 200.0);
  // No holes: every sample up to the last one committed is there.
  EXPECT_EQ(static_cast<int64_t>(samples.size()), (last_us - t_first_us) / period_us + 1);
  EXPECT_GE(static_cast<double>(samples.size()),
            (static_cast<double>(kill_us - t_first_us) * 1e-3 - 200.0) * 0.120);
  EXPECT_EQ(store->GetSession(id).value()->sample_count, static_cast<int64_t>(samples.size()));
}

TEST_P(SessionStoreContract, FirstAccountIsAdminAndTheLastAdminStays) {
  auto store = Open();
  const int64_t ann = store->AddInstructor("ann", "h", 1).value();
  const int64_t bea = store->AddInstructor("bea", "h", 2).value();
  const int64_t cal = store->AddInstructor("cal", "h", 3, /*admin=*/true).value();
  EXPECT_TRUE(store->FindInstructorById(ann).value()->admin);  // the first
  EXPECT_FALSE(store->FindInstructor("bea").value()->admin);
  EXPECT_TRUE(store->FindInstructorById(cal).value()->admin);
  auto list = store->ListInstructors().value();
  ASSERT_EQ(list.size(), 3u);
  EXPECT_TRUE(list[0].admin);
  EXPECT_FALSE(list[1].admin);
  // Two admins: one may go; the other is then the last and stays.
  ASSERT_TRUE(store->RemoveInstructor(ann, 10).ok());
  auto last = store->RemoveInstructor(cal, 11);
  ASSERT_FALSE(last.ok());
  EXPECT_EQ(last.error().code, core::ErrorCode::kConflict);
  EXPECT_NE(last.error().message.find("last admin"), std::string::npos);
  EXPECT_TRUE(store->FindInstructorById(cal).value().has_value());
  EXPECT_TRUE(store->RemoveInstructor(bea, 12).ok());  // not an admin
  auto gone = store->RemoveInstructor(bea, 13);
  ASSERT_FALSE(gone.ok());
  EXPECT_EQ(gone.error().code, core::ErrorCode::kNotFound);
  // A removed admin's name comes back as asked, not as it was.
  EXPECT_FALSE(
      store->FindInstructorById(store->AddInstructor("ann", "h2", 20).value()).value()->admin);
}

TEST_P(SessionStoreContract, ConcurrentRemovalsKeepOneAdmin) {
  auto store = Open();
  std::vector<int64_t> admins;
  for (const char* name : {"a1", "a2", "a3", "a4"}) {
    admins.push_back(store->AddInstructor(name, "h", 1, /*admin=*/true).value());
  }
  std::atomic<int> removed{0};
  std::vector<std::thread> threads;
  for (int64_t id : admins) {
    threads.emplace_back([&, id] {
      auto own = Open("bay-" + std::to_string(id));  // one connection each
      if (own->RemoveInstructor(id, 5).ok()) ++removed;
    });
  }
  for (auto& t : threads) t.join();
  EXPECT_EQ(removed.load(), 3);
  int live_admins = 0;
  const auto list = store->ListInstructors().value();
  for (const Instructor& who : list) live_admins += who.admin ? 1 : 0;
  EXPECT_EQ(live_admins, 1);
}

TEST_P(SessionStoreContract, DeletesTheTokensOfOneAccount) {
  auto store = Open();
  const int64_t ann = store->AddInstructor("ann", "h", 1).value();
  const int64_t bea = store->AddInstructor("bea", "h", 1).value();
  ASSERT_TRUE(store->AddToken({"a1", ann, 1, 1000}).ok());
  ASSERT_TRUE(store->AddToken({"a2", ann, 1, 1000}).ok());
  ASSERT_TRUE(store->AddToken({"b1", bea, 1, 1000}).ok());
  ASSERT_TRUE(store->DeleteTokensOf(ann).ok());
  EXPECT_FALSE(store->FindToken("a1").value().has_value());
  EXPECT_FALSE(store->FindToken("a2").value().has_value());
  EXPECT_TRUE(store->FindToken("b1").value().has_value());
}

TEST_P(SessionStoreContract, RenamesTrainees) {
  auto store = Open();
  const int64_t s1 = StartedSession(*store, "Bob");
  StartedSession(*store, "Alice");
  auto trainees = store->ListTrainees().value();
  ASSERT_EQ(trainees.size(), 2u);
  EXPECT_EQ(trainees[0].name, "Alice");  // name order
  const int64_t bob = store->GetSession(s1).value()->trainee_id;
  ASSERT_TRUE(store->RenameTrainee(bob, "Robert").ok());
  EXPECT_EQ(store->GetSession(s1).value()->trainee, "Robert");
  auto taken = store->RenameTrainee(bob, "Alice");
  ASSERT_FALSE(taken.ok());
  EXPECT_EQ(taken.error().code, core::ErrorCode::kConflict);
  EXPECT_NE(taken.error().message.find("merge"), std::string::npos);
  EXPECT_TRUE(store->RenameTrainee(bob, "Robert").ok());  // its own name: no change
  EXPECT_EQ(store->RenameTrainee(9999, "X").error().code, core::ErrorCode::kNotFound);
  EXPECT_FALSE(store->RenameTrainee(bob, "").ok());
  // A new session under the old name is a new trainee again.
  StartedSession(*store, "Bob");
  EXPECT_EQ(store->ListTrainees().value().size(), 3u);
}

TEST_P(SessionStoreContract, MergesTraineesMovingEverySession) {
  auto store = Open();
  const int64_t a1 = StartedSession(*store, "Bob S");
  const int64_t a2 = StartedSession(*store, "Bob S");
  ASSERT_TRUE(store->Append(a1, std::vector<Sample>{MakeSample(30, 1)}, {}).ok());
  const int64_t b1 = StartedSession(*store, "Bob Smith");
  auto other = Open("bay-2");  // sessions of another station move too
  const int64_t a3 = StartedSession(*other, "Bob S");
  const int64_t from = store->GetSession(a1).value()->trainee_id;
  const int64_t into = store->GetSession(b1).value()->trainee_id;
  auto moved = store->MergeTrainees(from, into);
  ASSERT_TRUE(moved.ok()) << moved.error().message;
  EXPECT_EQ(*moved, 3);
  for (int64_t id : {a1, a2, a3, b1}) {
    auto s = store->GetSession(id).value();
    EXPECT_EQ(s->trainee_id, into);
    EXPECT_EQ(s->trainee, "Bob Smith");
  }
  EXPECT_EQ(store->LoadSamples(a1).value().size(), 1u);  // the record is intact
  auto trainees = store->ListTrainees().value();
  ASSERT_EQ(trainees.size(), 1u);
  EXPECT_EQ(trainees[0].id, into);
  EXPECT_EQ(trainees[0].sessions, 4);
  // The merged-away trainee is gone; unknown ids and self-merges change nothing.
  EXPECT_EQ(store->MergeTrainees(from, into).error().code, core::ErrorCode::kNotFound);
  EXPECT_EQ(store->MergeTrainees(into, 9999).error().code, core::ErrorCode::kNotFound);
  EXPECT_FALSE(store->MergeTrainees(into, into).ok());
  EXPECT_EQ(store->ListTrainees().value()[0].sessions, 4);
}

// A commit that went through but whose answer was lost: the recorder sends
// the same batch again (and, meanwhile, more samples with it).
TEST_P(SessionStoreContract, RetriedBatchIsStoredOnce) {
  auto store = Open();
  const int64_t id = StartedSession(*store);
  std::vector<Sample> batch;
  for (int i = 1; i <= 3; ++i) {
    batch.push_back(MakeSample(100 + i, i));
    batch.back().seq = i;
  }
  std::vector<Event> events = {{101, EventKind::kShot, "ap", 1}};
  ASSERT_TRUE(store->Append(id, batch, events).ok());
  ASSERT_TRUE(store->Append(id, batch, events).ok());  // the retry
  for (int i = 4; i <= 5; ++i) {
    batch.push_back(MakeSample(100 + i, i));
    batch.back().seq = i;
  }
  events.push_back({104, EventKind::kView, "lat", 2});
  ASSERT_TRUE(store->Append(id, batch, events).ok());  // the retry grew
  const auto samples = store->LoadSamples(id).value();
  ASSERT_EQ(samples.size(), 5u);
  for (int i = 0; i < 5; ++i) EXPECT_EQ(samples[i].t_us, 101 + i);
  EXPECT_EQ(store->GetSession(id).value()->sample_count, 5);
  EXPECT_EQ(store->LoadEvents(id).value().size(), 2u);
  // Samples without a number (other writers) are all stored, ties included.
  const std::vector<Sample> plain = {MakeSample(200, 1), MakeSample(200, 1)};
  ASSERT_TRUE(store->Append(id, plain, {}).ok());
  EXPECT_EQ(store->LoadSamples(id).value().size(), 7u);
  EXPECT_EQ(store->GetSession(id).value()->sample_count, 7);
}

}  // namespace
}  // namespace station::server::sessions::testing
