// Tests of the session workflow: states, recording of poses and browser
// events, metrics on stop, set-up snapshot, events and crash recovery.
#include "server/sessions/session_service.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <thread>

#include "server/sessions/sqlite_db.h"
#include "server/sessions/sqlite_session_store.h"
#include "server/sessions/test_util.h"

namespace station::server::sessions {
namespace {

constexpr int64_t kSecond = 1'000'000;

class SessionServiceTest : public ::testing::Test {
 protected:
  SessionServiceTest() {
    store_ = std::move(SqliteSessionStore::Open(dir_ / "station.db")).value();
    ann_ = store_->AddInstructor("ann", "h", 1).value();
    service_ = MakeService();
  }
  std::unique_ptr<SessionService> MakeService() {
    SessionServiceOptions options;
    options.recorder.flush_period_ms = 10;
    return std::make_unique<SessionService>(
        *store_,
        [this] {
          SessionSetup setup;
          setup.calibration_json = R"({"cameras":[{"name":"left","rms_px":0.3}]})";
          setup.registration_json = R"({"fre_mm":0.4})";
          setup.targets = {{"lesion", Eigen::Vector3d(10, 0, 0)}};
          return setup;
        },
        options, [this] { return now_us_.load(); });
  }
  core::PoseMessage Pose(int64_t t_us, double x) {
    core::PoseMessage p;
    p.t_us = t_us;
    p.visible = true;
    p.tip = Eigen::Vector3d(x, 0, 0);
    p.rms_mm = 0.2;
    p.cameras = {"left", "right"};
    return p;
  }

  testing::TempDir dir_;
  std::atomic<int64_t> now_us_{1000 * kSecond};
  std::unique_ptr<SqliteSessionStore> store_;
  int64_t ann_ = 0;
  std::unique_ptr<SessionService> service_;
};

TEST_F(SessionServiceTest, RecordsPosesAndEventsAndComputesMetrics) {
  std::vector<std::string> notices;
  service_->SetEventListener([&](const std::string& text) { notices.push_back(text); });
  service_->OnBrowserMessage(core::ViewMessage{"ap"});  // before the session: sets the view
  auto created = service_->Create(ann_, "Zoë \"Z\" 李", "menisc", SessionMode::kLive);
  ASSERT_TRUE(created.ok()) << created.error().message;
  const int64_t id = created->id;
  EXPECT_FALSE(service_->Running().has_value());
  service_->OnPose(Pose(now_us_, 0));  // not recording yet: ignored

  auto started = service_->Start(id);
  ASSERT_TRUE(started.ok()) << started.error().message;
  EXPECT_EQ(service_->Running(), id);
  EXPECT_EQ(started->initial_view, "ap");
  EXPECT_NE(started->calibration_json.find("rms_px"), std::string::npos);
  EXPECT_EQ(started->registration_json, R"({"fre_mm":0.4})");
  // 2 s at 100 Hz moving 10 mm/s along x; a view change after 1 s.
  const int64_t t0 = now_us_;
  for (int i = 0; i <= 200; ++i) {
    service_->OnPose(Pose(t0 + i * 10'000, 0.1 * i));
    if (i == 100) {
      now_us_ = t0 + kSecond;
      service_->OnBrowserMessage(core::ViewMessage{"lat"});
    }
  }
  service_->OnBrowserMessage(core::ShotMessage{"lat"});  // ignored for shots in live mode
  service_->OnBrowserMessage(core::ViewMessage{"lat"});  // the view shown: no change
  // While recording, the counts so far appear as partial metrics.
  const auto live = service_->ToJsonWithLive(service_->Get(id).value());
  EXPECT_EQ(live["state"], "recording");
  EXPECT_EQ(live["metrics"]["shots"], 1);
  EXPECT_EQ(live["metrics"]["view_changes"], 1);
  EXPECT_TRUE(live["metrics"]["partial"].get<bool>());
  now_us_ = t0 + 2 * kSecond;
  auto stopped = service_->Stop(id);
  ASSERT_TRUE(stopped.ok()) << stopped.error().message;
  EXPECT_FALSE(service_->Running().has_value());
  EXPECT_EQ(stopped->sample_count, 201);
  const auto metrics = nlohmann::json::parse(stopped->metrics_json);
  EXPECT_DOUBLE_EQ(metrics["duration_s"].get<double>(), 2.0);
  EXPECT_NEAR(metrics["path_length_mm"].get<double>(), 20.0, 1e-3);
  EXPECT_NEAR(metrics["mean_speed_mm_s"].get<double>(), 10.0, 1e-3);
  EXPECT_EQ(metrics["view_changes"], 1);
  EXPECT_EQ(metrics["shots"], 1);
  EXPECT_DOUBLE_EQ(metrics["time_per_view_s"]["ap"].get<double>(), 1.0);
  EXPECT_DOUBLE_EQ(metrics["time_per_view_s"]["lat"].get<double>(), 1.0);
  EXPECT_NEAR(metrics["targets"][0]["closest_mm"].get<double>(), 0.0, 1e-9);
  // The samples carry the view shown when each was taken.
  auto path = service_->Path(id);
  ASSERT_TRUE(path.ok());
  EXPECT_EQ(path->front().view, "ap");
  EXPECT_EQ(path->back().view, "lat");
  EXPECT_EQ(path->front().cameras, "left,right");
  // Start and stop were announced.
  ASSERT_EQ(notices.size(), 2u);
  const auto n0 = nlohmann::json::parse(notices[0]);
  EXPECT_EQ(n0["type"], "session");
  EXPECT_EQ(n0["event"], "started");
  EXPECT_EQ(n0["trainee"], "Zoë \"Z\" 李");
  const auto n1 = nlohmann::json::parse(notices[1]);
  EXPECT_EQ(n1["event"], "stopped");
  EXPECT_TRUE(n1["metrics"].is_object());
  const auto listed = SessionService::ToJson(stopped.value(), true);
  EXPECT_EQ(listed["state"], "stopped");
  EXPECT_EQ(listed["calibration"]["cameras"][0]["name"], "left");
}

TEST_F(SessionServiceTest, EnforcesStates) {
  const int64_t a = service_->Create(ann_, "A", "", SessionMode::kLive)->id;
  const int64_t b = service_->Create(ann_, "B", "", SessionMode::kRealistic)->id;
  EXPECT_EQ(service_->Stop(a).error().code, core::ErrorCode::kConflict);
  ASSERT_TRUE(service_->Start(a).ok());
  // One recording at a time.
  auto second = service_->Start(b);
  ASSERT_FALSE(second.ok());
  EXPECT_EQ(second.error().code, core::ErrorCode::kConflict);
  EXPECT_EQ(service_->Start(a).error().code, core::ErrorCode::kConflict);
  EXPECT_EQ(service_->Stop(b).error().code, core::ErrorCode::kConflict);
  ASSERT_TRUE(service_->Stop(a).ok());
  EXPECT_EQ(service_->Stop(a).error().code, core::ErrorCode::kConflict);
  EXPECT_EQ(service_->Start(a).error().code, core::ErrorCode::kConflict);  // recorded already
  ASSERT_TRUE(service_->Start(b).ok());
  EXPECT_EQ(service_->Start(999).error().code, core::ErrorCode::kNotFound);
  EXPECT_EQ(service_->Stop(999).error().code, core::ErrorCode::kNotFound);
  EXPECT_EQ(service_->Get(999).error().code, core::ErrorCode::kNotFound);
  EXPECT_EQ(service_->Path(999).error().code, core::ErrorCode::kNotFound);
  EXPECT_EQ(service_->List()->size(), 2u);
}

TEST_F(SessionServiceTest, ValidatesTraineeAndTask) {
  EXPECT_EQ(service_->Create(ann_, "", "x", SessionMode::kLive).error().code,
            core::ErrorCode::kInvalidArgument);
  EXPECT_EQ(service_->Create(ann_, std::string(129, 'a'), "x", SessionMode::kLive).error().code,
            core::ErrorCode::kInvalidArgument);
  EXPECT_EQ(service_->Create(ann_, "ok", "bad\x01", SessionMode::kLive).error().code,
            core::ErrorCode::kInvalidArgument);
  EXPECT_EQ(service_->Create(ann_, "bad\xff", "", SessionMode::kLive).error().code,
            core::ErrorCode::kInvalidArgument);
  EXPECT_TRUE(service_->Create(ann_, std::string(128, 'a'), "", SessionMode::kLive).ok());
  EXPECT_TRUE(service_->List()->size() == 1);
}

TEST_F(SessionServiceTest, CountsShotsInRealisticMode) {
  const int64_t id = service_->Create(ann_, "A", "", SessionMode::kRealistic)->id;
  ASSERT_TRUE(service_->Start(id).ok());
  service_->OnBrowserMessage(core::ShotMessage{"ap"});
  service_->OnBrowserMessage(core::ViewMessage{"lat"});
  service_->OnBrowserMessage(core::ShotMessage{"lat"});
  service_->OnBrowserMessage(core::ShotMessage{"lat"});
  ASSERT_TRUE(service_->Live(id).has_value());
  EXPECT_EQ(service_->Live(id)->shots, 3);
  EXPECT_EQ(service_->Live(id)->view_changes, 1);
  now_us_ += 10 * kSecond;
  auto stopped = service_->Stop(id);
  ASSERT_TRUE(stopped.ok());
  EXPECT_FALSE(service_->Live(id).has_value());
  EXPECT_TRUE(service_->ToJsonWithLive(stopped.value())["metrics"]["partial"].is_null());
  const auto metrics = nlohmann::json::parse(stopped->metrics_json);
  EXPECT_EQ(metrics["shots"], 3);
  EXPECT_EQ(metrics["view_changes"], 1);
  EXPECT_NEAR(metrics["exposure_s"].get<double>(), 3 * 0.2, 1e-12);
}

// Target views are kept with the session: a server restart between setting
// them and the stop keeps them, and the stop scores them.
TEST_F(SessionServiceTest, TargetViewsSurviveARestart) {
  const int64_t id = service_->Create(ann_, "A", "hip", SessionMode::kRealistic)->id;
  const std::vector<TargetView> views{{"true AP", {0, 0}, 4}, {"Dunn", {45, 0}, 3}};
  ASSERT_TRUE(service_->SetTargetViews(id, views).ok());
  service_.reset();
  store_.reset();
  store_ = std::move(SqliteSessionStore::Open(dir_ / "station.db")).value();
  service_ = MakeService();
  auto kept = service_->TargetViews(id);
  ASSERT_EQ(kept.size(), 2u);
  EXPECT_EQ(kept[1].name, "Dunn");
  EXPECT_DOUBLE_EQ(kept[1].angles.orbital_deg, 45);
  EXPECT_DOUBLE_EQ(kept[1].tolerance_deg, 3);
  EXPECT_EQ(SessionService::ToJson(service_->Get(id).value())["target_views"].size(), 2u);

  ASSERT_TRUE(service_->Start(id).ok());
  service_->OnBrowserMessage(core::ShotMessage{"custom", core::CarmAngles{2, 1}});
  now_us_ += kSecond;
  auto stopped = service_->Stop(id);
  ASSERT_TRUE(stopped.ok()) << stopped.error().message;
  const auto metrics = nlohmann::json::parse(stopped->metrics_json);
  ASSERT_EQ(metrics["target_views"].size(), 2u) << metrics.dump();
  EXPECT_EQ(metrics["target_views"][0]["achieved"], true);
  EXPECT_EQ(metrics["target_views"][1]["achieved"], false);
  // Scored: a stopped session's target views are fixed.
  EXPECT_EQ(service_->SetTargetViews(id, views).error().code, core::ErrorCode::kConflict);
}

// A session left recording by a crash is closed on the next start-up.
TEST_F(SessionServiceTest, RecoversSessionsInterruptedByACrash) {
  // What a process killed while recording leaves behind: a started session
  // with samples and no stop.
  const int64_t id = store_->CreateSession("A", "", SessionMode::kLive, ann_, now_us_).value();
  const int64_t t0 = now_us_;
  ASSERT_TRUE(store_->MarkStarted(id, t0, "", "", "ap").ok());
  std::vector<Sample> samples;
  for (int i = 0; i < 50; ++i) {
    Sample s;
    s.t_us = t0 + i * 20'000;
    s.visible = true;
    s.tip[1] = i;
    samples.push_back(s);
  }
  ASSERT_TRUE(store_->Append(id, samples, {}).ok());
  auto restarted = MakeService();
  auto s = restarted->Get(id);
  ASSERT_TRUE(s.ok());
  ASSERT_TRUE(s->stopped_us.has_value());
  EXPECT_EQ(*s->stopped_us, t0 + 49 * 20'000);  // the last sample
  const auto metrics = nlohmann::json::parse(s->metrics_json);
  EXPECT_EQ(metrics["interrupted"], true);
  EXPECT_EQ(metrics["samples"], 50);
  EXPECT_FALSE(restarted->Running().has_value());
}

// A stop that cannot be stored (here another writer holds the database)
// leaves the session "stopping": still recording in the store, no new
// session meanwhile; once the database is free the end is stored, with the
// first attempt's end time, and announced once.
TEST(SessionService, KeepsASessionRunningUntilItsStopIsStored) {
  testing::TempDir dir;
  SqliteSessionStoreOptions store_options;
  store_options.busy_timeout_ms = 20;
  auto store = std::move(SqliteSessionStore::Open(dir / "station.db", store_options)).value();
  const int64_t ann = store->AddInstructor("ann", "h", 1).value();
  std::atomic<int64_t> now_us{1000 * kSecond};
  SessionServiceOptions options;
  options.recorder.flush_period_ms = 10;
  SessionService service(*store, nullptr, options, [&] { return now_us.load(); });
  std::vector<std::string> notices;
  service.SetEventListener([&](const std::string& text) { notices.push_back(text); });
  const int64_t id = service.Create(ann, "Bob", "", SessionMode::kLive).value().id;
  const int64_t next = service.Create(ann, "Cy", "", SessionMode::kLive).value().id;
  ASSERT_TRUE(service.Start(id).ok());
  now_us += 10 * kSecond;
  auto writer = std::move(Database::Open(dir / "station.db", {})).value();
  ASSERT_TRUE(writer->Begin().ok());  // holds the write lock
  ASSERT_TRUE(service.Stop(id).ok());
  EXPECT_TRUE(service.Stopping(id));
  EXPECT_EQ(service.Running(), std::optional<int64_t>(id));
  EXPECT_EQ(SessionService::ToJson(service.Get(id).value())["state"], "recording");
  EXPECT_EQ(service.ToJsonWithLive(service.Get(id).value())["state"], "stopping");
  auto second = service.Start(next);  // refused before it touches the store
  ASSERT_FALSE(second.ok());
  EXPECT_EQ(second.error().code, core::ErrorCode::kConflict);
  now_us += 5 * kSecond;
  ASSERT_TRUE(service.Stop(id).ok());  // asked again: still stopping
  ASSERT_TRUE(writer->Commit().ok());
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(10);
  while (service.Stopping(id) && std::chrono::steady_clock::now() < deadline)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  ASSERT_FALSE(service.Stopping(id));
  EXPECT_EQ(service.Get(id).value().stopped_us, std::optional<int64_t>(1010 * kSecond));
  EXPECT_FALSE(service.Running().has_value());
  ASSERT_EQ(notices.size(), 2u);  // started, then stopped once
  EXPECT_NE(notices[1].find("\"stopped\""), std::string::npos);
}

// A page that floods view/shot messages cannot grow a session without
// bound: past the cap events are dropped and counted.
TEST(SessionService, CapsTheEventsOfASession) {
  testing::TempDir dir;
  auto store = std::move(SqliteSessionStore::Open(dir / "station.db")).value();
  const int64_t ann = store->AddInstructor("ann", "h", 1).value();
  SessionServiceOptions options;
  options.recorder.flush_period_ms = 10;
  options.max_events_per_session = 5;
  SessionService service(*store, nullptr, options);
  const int64_t id = service.Create(ann, "Bob", "", SessionMode::kLive).value().id;
  ASSERT_TRUE(service.Start(id).ok());
  for (int i = 0; i < 20; ++i) service.OnBrowserMessage(core::ViewMessage{i % 2 ? "ap" : "lat"});
  ASSERT_TRUE(service.Live(id).has_value());
  EXPECT_EQ(service.Live(id)->events, 5);
  EXPECT_EQ(service.Live(id)->events_dropped, 15);
  EXPECT_EQ(service.Live(id)->view_changes, 5);
  ASSERT_TRUE(service.Stop(id).ok());
  EXPECT_EQ(store->LoadEvents(id).value().size(), 5u);
  options.max_events_per_session = 0;
  EXPECT_FALSE(options.Validate().ok());
}

// In a shared database, a station's start-up leaves the sessions another
// station is recording alone.
TEST_F(SessionServiceTest, RecoverLeavesOtherStationsRecordings) {
  SqliteSessionStoreOptions other;
  other.station_name = "bay-2";
  auto bay2 = std::move(SqliteSessionStore::Open(dir_ / "station.db", other)).value();
  const int64_t id = bay2->CreateSession("B", "", SessionMode::kLive, ann_, now_us_).value();
  ASSERT_TRUE(bay2->MarkStarted(id, now_us_, "", "", "ap").ok());
  auto restarted = MakeService();  // this station ("station") starts up
  auto s = restarted->Get(id);
  ASSERT_TRUE(s.ok());
  EXPECT_FALSE(s->stopped_us.has_value());
  EXPECT_EQ(s->station, "bay-2");
}

}  // namespace
}  // namespace station::server::sessions
