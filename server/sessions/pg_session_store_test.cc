// Tests of PgSessionStore against a real PostgreSQL that this binary starts
// once (PgTestCluster), with a fresh database per test: the SessionStore
// contract, schema versions, clear connection errors, and outages (a
// database restart during a recording).
#include "server/sessions/pg_session_store.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <sstream>
#include <thread>

#include "core/check.h"
#include "core/io/clock.h"
#include "server/sessions/pg_test_cluster.h"
#include "server/sessions/sample_recorder.h"
#include "server/sessions/session_service.h"
#include "server/sessions/session_store_contract.h"
#include "server/sessions/store_factory.h"
#include "server/sessions/user_command.h"

namespace station::server::sessions {
namespace {

using testing::MakeSample;
using testing::PgTestCluster;
using testing::SessionStoreContract;
using testing::StartedSession;

// The one cluster of this binary, started on first use and stopped at exit.
PgTestCluster& Cluster() {
  static std::unique_ptr<PgTestCluster> cluster = [] {
    auto started = PgTestCluster::Start();
    STATION_CHECK(started.ok(), started.ok() ? "" : started.error().message);
    return std::move(started).value();
  }();
  return *cluster;
}

std::string Unavailable() {
  return PgTestCluster::FindBinDir().empty()
             ? "no PostgreSQL server binaries under /usr/lib/postgresql/*/bin (install the "
               "Debian package 'postgresql': scripts/install-deps)"
             : "";
}

core::Result<std::unique_ptr<SessionStore>> OpenPg(const std::string& url,
                                                   const std::string& station) {
  PgSessionStoreOptions options;
  options.station_name = station;
  auto store = PgSessionStore::Open(url, options);
  if (!store.ok()) return store.error();
  return std::unique_ptr<SessionStore>(std::move(store).value());
}

INSTANTIATE_TEST_SUITE_P(
    Pg, SessionStoreContract,
    ::testing::Values(testing::StoreBackend{
        "postgresql", [](const std::filesystem::path&) { return Cluster().CreateDatabase(); },
        OpenPg, Unavailable}),
    testing::BackendName);

class PgSessionStoreTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (const std::string why = Unavailable(); !why.empty()) {
      GTEST_SKIP() << "\n*** SKIPPED: PostgreSQL tests cannot run here: " << why << " ***\n";
    }
    auto url = Cluster().CreateDatabase();
    ASSERT_TRUE(url.ok()) << url.error().message;
    url_ = *url;
  }
  std::unique_ptr<PgSessionStore> Open(PgSessionStoreOptions options = {}) {
    auto store = PgSessionStore::Open(url_, options);
    STATION_CHECK(store.ok(), store.ok() ? "" : store.error().message);
    return std::move(store).value();
  }
  std::string url_;
};

TEST_F(PgSessionStoreTest, RecordsTheSchemaVersionAndRefusesANewerOne) {
  {
    auto store = Open();
    EXPECT_EQ(store->SchemaVersion().value(), PgLatestSchemaVersion());
  }
  {
    auto again = Open();  // reopening migrates nothing
    EXPECT_EQ(again->SchemaVersion().value(), PgLatestSchemaVersion());
    auto conn = PgConnection::Connect(url_, 5);
    ASSERT_TRUE(conn.ok());
    ASSERT_TRUE((*conn)->Exec("UPDATE station_schema SET version = 999").ok());
  }
  auto refused = PgSessionStore::Open(url_);
  ASSERT_FALSE(refused.ok());
  EXPECT_NE(refused.error().message.find("schema version 999, newer than this build"),
            std::string::npos)
      << refused.error().message;
  EXPECT_NE(refused.error().message.find(url_), std::string::npos);
}

// Stations starting at the same moment on a new database: the advisory lock
// lets one migrate while the others wait, and all open.
TEST_F(PgSessionStoreTest, StationsStartingTogetherMigrateOnce) {
  std::atomic<int> opened{0};
  std::vector<std::thread> stations;
  for (int i = 0; i < 4; ++i) {
    stations.emplace_back([&] {
      if (PgSessionStore::Open(url_).ok()) ++opened;
    });
  }
  for (auto& t : stations) t.join();
  EXPECT_EQ(opened.load(), 4);
  EXPECT_EQ(Open()->SchemaVersion().value(), PgLatestSchemaVersion());
}

TEST_F(PgSessionStoreTest, ConnectionErrorsNameTheUrlWithoutThePassword) {
  // Nothing listens on port 1 of the loopback: refused at once.
  auto refused = PgSessionStore::Open("postgresql://ann:hunter2@127.0.0.1:1/station");
  ASSERT_FALSE(refused.ok());
  const std::string& message = refused.error().message;
  EXPECT_NE(message.find("postgresql://ann:***@127.0.0.1:1/station"), std::string::npos) << message;
  EXPECT_EQ(message.find("hunter2"), std::string::npos) << message;
  auto wrong_db = PgSessionStore::Open(Cluster().Url("no_such_database"));
  ASSERT_FALSE(wrong_db.ok());
  EXPECT_NE(wrong_db.error().message.find("no_such_database"), std::string::npos);
  auto not_pg = OpenSessionStore({"mysql://ann:pw@h/db", "/nonexistent", "x"});
  ASSERT_FALSE(not_pg.ok());
  EXPECT_NE(not_pg.error().message.find("expected postgresql://"), std::string::npos);
  EXPECT_EQ(not_pg.error().message.find(":pw@"), std::string::npos);
}

// Feeds `count` samples at 120 Hz to `recorder`, while `fault` runs on its
// own thread after `fault_after` samples. Returns what was fed.
std::vector<Sample> RecordAt120Hz(SampleRecorder& recorder, int count, int fault_after,
                                  const std::function<void()>& fault) {
  std::vector<Sample> fed;
  std::thread faulting;
  const auto start = std::chrono::steady_clock::now();
  for (int k = 0; k < count; ++k) {
    std::this_thread::sleep_until(start + std::chrono::microseconds(k * 8333));
    if (k == fault_after) faulting = std::thread(fault);
    Sample s = MakeSample(1000 + k * 8333, 0.5 * k);
    fed.push_back(s);
    recorder.Add(std::move(s));
  }
  if (faulting.joinable()) faulting.join();
  // The database is back: the buffer drains within the back-off (<= 1 s)
  // plus a batch period; stopping earlier would test the stop, not this.
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(10);
  while (recorder.stats().buffered > 0 && std::chrono::steady_clock::now() < deadline)
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  return fed;
}

// The database restarts during a recording: the station keeps the samples
// in its buffer, reconnects and writes them all, in order.
TEST_F(PgSessionStoreTest, RestartDuringRecordingLosesNoSampleThatFitsTheBuffer) {
  auto store = Open();
  const int64_t id = StartedSession(*store);
  SampleRecorder recorder(*store, id);
  std::atomic<int64_t> max_buffered{0};
  const auto fed = RecordAt120Hz(recorder, 480, 120, [&] {
    ASSERT_TRUE(Cluster().Stop().ok());
    std::this_thread::sleep_for(std::chrono::milliseconds(800));
    max_buffered = recorder.stats().buffered;
    ASSERT_TRUE(Cluster().Restart().ok());
  });
  ASSERT_TRUE(recorder.Stop().ok());
  const auto stats = recorder.stats();
  std::printf("outage: %lld samples buffered at most, %lld failed batches, 0 lost expected\n",
              static_cast<long long>(max_buffered.load()),
              static_cast<long long>(stats.write_errors));
  EXPECT_GT(stats.write_errors, 0);    // the outage was real
  EXPECT_GT(max_buffered.load(), 60);  // ~0.8 s at 120 Hz waited in the buffer
  EXPECT_EQ(stats.samples_dropped, 0);
  auto samples = store->LoadSamples(id).value();
  ASSERT_EQ(samples.size(), fed.size());
  for (size_t k = 0; k < fed.size(); ++k) ASSERT_EQ(samples[k].t_us, fed[k].t_us) << k;
  auto session = store->GetSession(id).value();
  EXPECT_EQ(session->sample_count, static_cast<int64_t>(fed.size()));
  EXPECT_EQ(session->samples_lost, 0);
}

// An outage longer than the buffer: the oldest samples are given up, and
// the session says how many, so stored + lost = fed.
TEST_F(PgSessionStoreTest, LongerOutageRecordsWhatWasLost) {
  auto store = Open();
  const int64_t id = StartedSession(*store);
  SampleRecorderOptions small;
  small.queue_capacity = 40;  // a third of a second at 120 Hz
  SampleRecorder recorder(*store, id, small);
  const auto fed = RecordAt120Hz(recorder, 360, 60, [&] {
    ASSERT_TRUE(Cluster().Stop().ok());
    std::this_thread::sleep_for(std::chrono::milliseconds(1000));
    ASSERT_TRUE(Cluster().Restart().ok());
  });
  EXPECT_FALSE(recorder.Stop().ok());  // it says samples were lost
  const auto stats = recorder.stats();
  EXPECT_GT(stats.samples_dropped, 40);
  const auto session = store->GetSession(id).value();
  const auto stored = static_cast<int64_t>(store->LoadSamples(id).value().size());
  EXPECT_EQ(session->samples_lost, stats.samples_dropped);
  EXPECT_EQ(stored + session->samples_lost, static_cast<int64_t>(fed.size()));
  EXPECT_EQ(session->sample_count, stored);
}

// `station-server user ... --database URL`: one centre's accounts from any
// station.
TEST_F(PgSessionStoreTest, UserCommandsWorkOnTheSharedDatabase) {
  const StoreLocation where{.database_url = url_, .data_dir = "/nonexistent", .station_name = "b"};
  const auto hash = PasswordHashOptions::Minimum();
  std::ostringstream out, err;
  std::istringstream password("tibia-fibula-42\n"), fresh("femur-patella-7\n"),
      second("tibia-fibula-43\n");
  ASSERT_EQ(RunUserAdd("ann", where, password, out, err, hash), 0) << err.str();
  EXPECT_NE(out.str().find("(admin)"), std::string::npos) << out.str();  // the first
  ASSERT_EQ(RunUserAdd("bea", where, second, out, err, hash, /*admin=*/true), 0) << err.str();
  EXPECT_NE(out.str().find("PostgreSQL postgresql://"), std::string::npos) << out.str();
  ASSERT_EQ(RunUserPasswd("ann", where, fresh, out, err, hash), 0) << err.str();
  std::ostringstream listed;
  ASSERT_EQ(RunUserList(where, listed, err), 0) << err.str();
  EXPECT_EQ(listed.str().substr(0, 4), "ann\t");
  ASSERT_EQ(RunUserRemove("ann", where, out, err), 0) << err.str();
  std::ostringstream after;
  ASSERT_EQ(RunUserList(where, after, err), 0);
  const std::string left = after.str();
  EXPECT_EQ(left.substr(0, 4), "bea\t");
  EXPECT_EQ(std::count(left.begin(), left.end(), '\n'), 1);
  EXPECT_FALSE(std::filesystem::exists("/nonexistent"));  // --data was not touched
}

core::PoseMessage PoseAt(int64_t t_us, double x) {
  core::PoseMessage p;
  p.t_us = t_us;
  p.visible = true;
  p.tip = Eigen::Vector3d(x, 0, 0);
  p.rms_mm = 0.2;
  p.cameras = {"left", "right"};
  return p;
}

// A session with `before` poses stored, then the database stopped, `during`
// more poses (buffered) and the stop asked for during the outage.
struct StoppedInOutage {
  int64_t id = 0;
  int64_t fed = 0;
};
StoppedInOutage StopDuringOutage(SessionService& service, int64_t instructor, int before,
                                 int during) {
  StoppedInOutage out;
  out.id = service.Create(instructor, "Bob", "drill", SessionMode::kLive).value().id;
  STATION_CHECK(service.Start(out.id).ok(), "start");
  int64_t t = core::SystemNowUs();
  for (int i = 0; i < before; ++i)
    service.OnPose(PoseAt(t += 8333, 0.1 * static_cast<double>(++out.fed)));
  std::this_thread::sleep_for(std::chrono::milliseconds(300));  // written
  STATION_CHECK(Cluster().Stop().ok(), "stop the database");
  for (int i = 0; i < during; ++i)
    service.OnPose(PoseAt(t += 8333, 0.1 * static_cast<double>(++out.fed)));
  return out;
}

bool WaitUntilStopped(SessionService& service, int64_t id, int seconds) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(seconds);
  while (service.Stopping(id) && std::chrono::steady_clock::now() < deadline)
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  return !service.Stopping(id);
}

// Stopped while the database is away: the session is "stopping", keeps its
// buffer, and when the database returns writes it all and stores the end.
TEST_F(PgSessionStoreTest, StopDuringAnOutageFlushesTheBufferWhenTheDatabaseReturns) {
  auto store = Open();
  const int64_t ann = store->AddInstructor("ann", "h", 1).value();
  SessionService service(*store, SetupProvider{});
  const auto run = StopDuringOutage(service, ann, 120, 240);
  auto stopping = service.Stop(run.id);
  ASSERT_TRUE(stopping.ok()) << stopping.error().message;
  EXPECT_TRUE(service.Stopping(run.id));
  EXPECT_EQ(service.ToJsonWithLive(*stopping)["state"], "stopping");
  EXPECT_TRUE(service.Running().has_value());      // no new session meanwhile
  service.OnPose(PoseAt(core::SystemNowUs(), 9));  // after the stop: not recorded
  std::this_thread::sleep_for(std::chrono::milliseconds(1000));
  EXPECT_TRUE(service.Stopping(run.id));  // still waiting for the database
  ASSERT_TRUE(Cluster().Restart().ok());
  ASSERT_TRUE(WaitUntilStopped(service, run.id, 20));
  EXPECT_FALSE(service.Running().has_value());
  const auto session = store->GetSession(run.id).value();
  ASSERT_TRUE(session->stopped_us.has_value());
  EXPECT_FALSE(session->metrics_json.empty());
  EXPECT_EQ(session->samples_lost, 0);
  EXPECT_EQ(session->sample_count, run.fed);
  EXPECT_EQ(static_cast<int64_t>(store->LoadSamples(run.id).value().size()), run.fed);
}

// An outage longer than the stopping session waits: what is left is given
// up and recorded as lost when the database returns; stored + lost = fed.
TEST_F(PgSessionStoreTest, StopDuringALongOutageRecordsWhatWasFinallyLost) {
  auto store = Open();
  const int64_t ann = store->AddInstructor("ann", "h", 1).value();
  SessionServiceOptions options;
  options.recorder.drain_timeout_ms = 300;
  SessionService service(*store, SetupProvider{}, options);
  const auto run = StopDuringOutage(service, ann, 120, 240);
  ASSERT_TRUE(service.Stop(run.id).ok());
  std::this_thread::sleep_for(std::chrono::milliseconds(1200));  // past the drain timeout
  EXPECT_TRUE(service.Stopping(run.id));                         // the end is not stored yet
  ASSERT_TRUE(Cluster().Restart().ok());
  ASSERT_TRUE(WaitUntilStopped(service, run.id, 20));
  const auto session = store->GetSession(run.id).value();
  ASSERT_TRUE(session->stopped_us.has_value());
  EXPECT_EQ(session->samples_lost, 240);
  EXPECT_EQ(session->sample_count, 120);
  EXPECT_EQ(session->sample_count + session->samples_lost, run.fed);
}

}  // namespace
}  // namespace station::server::sessions
