// Tests of the sessions REST routes through the server's router: every
// endpoint, 401s, expired tokens, bad ids, bad JSON, a trainee name with
// quotes and unicode, CSV download.
#include "server/sessions/session_routes.h"

#include <gtest/gtest.h>

#include <atomic>

#include "server/net/route_call_test_support.h"
#include "server/sessions/sqlite_session_store.h"
#include "server/sessions/test_util.h"

namespace station::server::sessions {
namespace {

using nlohmann::json;
using server::net::HttpRequest;
using server::net::HttpResponse;

constexpr int64_t kSecond = 1'000'000;
const std::string kTrainee = "Zoë \"Z\" O'Neil, 李";

class SessionRoutesTest : public ::testing::Test {
 protected:
  SessionRoutesTest() {
    store_ = std::move(SqliteSessionStore::Open(dir_ / "station.db")).value();
    AccountsOptions options;
    options.hash = PasswordHashOptions::Minimum();
    options.token_lifetime_us = 3600 * kSecond;
    auto clock = [this] { return now_us_.load(); };
    accounts_ = std::make_unique<Accounts>(*store_, options, clock);
    SessionServiceOptions service_options;
    service_options.recorder.flush_period_ms = 10;
    service_ = std::make_unique<SessionService>(
        *store_,
        [] {
          return SessionSetup{R"({"cameras":[]})", "", {}};
        },
        service_options, clock);
    AddSessionRoutes(router_, *accounts_, *service_);
    STATION_CHECK(accounts_->CreateInstructor("ann", "tibia-fibula-42").ok(), "instructor");
  }

  HttpResponse Call(const std::string& method, const std::string& target,
                    const std::string& body = "", const std::string& token = "") {
    return server::net::testing::CallRoute(router_, method, target, body, token);
  }
  std::string Login() {
    auto r = Call("POST", "/api/login", R"({"user":"ann","password":"tibia-fibula-42"})");
    STATION_CHECK(r.status == 200, r.body);
    return json::parse(r.body)["token"];
  }
  static std::string Error(const HttpResponse& r) { return json::parse(r.body).value("error", ""); }

  testing::TempDir dir_;
  std::atomic<int64_t> now_us_{1'765'000'000 * kSecond};
  std::unique_ptr<SqliteSessionStore> store_;
  std::unique_ptr<Accounts> accounts_;
  std::unique_ptr<SessionService> service_;
  server::net::Router router_;
};

TEST_F(SessionRoutesTest, LoginGivesTokenAndExpiry) {
  auto r = Call("POST", "/api/login", R"({"user":"ann","password":"tibia-fibula-42"})");
  ASSERT_EQ(r.status, 200) << r.body;
  const auto j = json::parse(r.body);
  EXPECT_EQ(j["token"].get<std::string>().size(), 64u);
  EXPECT_EQ(j["expires_us"], now_us_ + 3600 * kSecond);
}

// Issue 15: a token can be revoked before it expires (a shared lab PC).
TEST_F(SessionRoutesTest, LogoutRevokesTheTokenOnly) {
  const std::string token = Login();
  const std::string other = Login();
  ASSERT_EQ(Call("GET", "/api/sessions", "", token).status, 200);
  EXPECT_EQ(Call("POST", "/api/logout", "", token).status, 204);
  EXPECT_EQ(Call("GET", "/api/sessions", "", token).status, 401);
  EXPECT_EQ(Call("GET", "/api/sessions", "", other).status, 200);  // another login stays
  EXPECT_EQ(Call("POST", "/api/logout", "", token).status, 401);   // already revoked
  EXPECT_EQ(Call("POST", "/api/logout").status, 401);
}

TEST_F(SessionRoutesTest, LoginRejectsBadInput) {
  EXPECT_EQ(Call("POST", "/api/login", R"({"user":"ann","password":"nope-nope-1"})").status, 401);
  EXPECT_EQ(Call("POST", "/api/login", "{bad json").status, 400);
  EXPECT_EQ(Call("POST", "/api/login", "[1,2]").status, 400);
  EXPECT_EQ(Call("POST", "/api/login", R"({"user":"ann"})").status, 400);
  EXPECT_EQ(Call("POST", "/api/login", R"({"user":1,"password":"x"})").status, 400);
  EXPECT_NE(Error(Call("POST", "/api/login", "{bad json")).find("not valid JSON"),
            std::string::npos);
  EXPECT_EQ(Call("POST", "/api/login", std::string(70 * 1024, ' ')).status, 413);
}

TEST_F(SessionRoutesTest, LoginIsRateLimitedWithRetryAfter) {
  for (int i = 0; i < 5; ++i) {
    EXPECT_EQ(Call("POST", "/api/login", R"({"user":"ann","password":"wrong-password"})").status,
              401);
  }
  auto r = Call("POST", "/api/login", R"({"user":"ann","password":"tibia-fibula-42"})");
  ASSERT_EQ(r.status, 429);
  bool has_retry_after = false;
  for (const auto& [name, value] : r.headers) {
    if (name == "Retry-After") has_retry_after = std::stoi(value) > 0;
  }
  EXPECT_TRUE(has_retry_after);
  now_us_ += 61 * kSecond;
  EXPECT_EQ(Call("POST", "/api/login", R"({"user":"ann","password":"tibia-fibula-42"})").status,
            200);
}

TEST_F(SessionRoutesTest, EveryInstructorEndpointNeedsAValidToken) {
  const std::string token = Login();
  ASSERT_EQ(Call("POST", "/api/sessions", R"({"trainee":"A","task":"t"})", token).status, 201);
  const std::vector<std::pair<std::string, std::string>> endpoints = {
      {"POST", "/api/sessions"},
      {"GET", "/api/sessions"},
      {"GET", "/api/sessions/1"},
      {"POST", "/api/sessions/1/start"},
      {"POST", "/api/sessions/1/stop"},
      {"GET", "/api/sessions/1/path"},
      {"GET", "/api/sessions/1/path?format=csv"},
      {"GET", "/api/sessions/1/path?format=mha"}};
  for (const auto& [method, target] : endpoints) {
    SCOPED_TRACE(method + " " + target);
    // No header, a wrong token, another scheme.
    EXPECT_EQ(Call(method, target, R"({"trainee":"B"})").status, 401);
    EXPECT_EQ(Call(method, target, R"({"trainee":"B"})", std::string(64, 'f')).status, 401);
    HttpRequest basic;
    basic.method = method;
    basic.target = target;
    ASSERT_TRUE(server::net::ParseTarget(target, &basic.path, &basic.query));
    basic.headers["authorization"] = "Basic YW5uOng=";
    EXPECT_EQ(router_.Handle(basic)->status, 401);
  }
  // Expired tokens fail everywhere too.
  now_us_ += 3600 * kSecond;
  auto expired = Call("GET", "/api/sessions", "", token);
  EXPECT_EQ(expired.status, 401);
  EXPECT_NE(Error(expired).find("expired"), std::string::npos);
  bool challenge = false;
  for (const auto& [name, value] : expired.headers) challenge |= name == "WWW-Authenticate";
  EXPECT_TRUE(challenge);
  EXPECT_EQ(Call("GET", "/api/sessions", "", Login()).status, 200);
}

// Sessions of two stations in one database: each carries its station, and
// ?station= lists one station's.
TEST_F(SessionRoutesTest, ListsAndFiltersByStation) {
  const std::string token = Login();
  ASSERT_EQ(Call("POST", "/api/sessions", R"({"trainee":"A"})", token).status, 201);
  SqliteSessionStoreOptions other;
  other.station_name = "bay-2";
  auto bay2 = std::move(SqliteSessionStore::Open(dir_ / "station.db", other)).value();
  const int64_t ann = bay2->FindInstructor("ann").value()->id;
  ASSERT_TRUE(bay2->CreateSession("B", "", SessionMode::kLive, ann, 5).ok());
  auto all = json::parse(Call("GET", "/api/sessions", "", token).body);
  ASSERT_EQ(all.size(), 2u);
  EXPECT_EQ(all[0]["station"], "bay-2");
  EXPECT_EQ(all[1]["station"], "station");  // this store's default name
  EXPECT_EQ(all[1]["samples_lost"], 0);
  auto only = json::parse(Call("GET", "/api/sessions?station=bay-2", "", token).body);
  ASSERT_EQ(only.size(), 1u);
  EXPECT_EQ(only[0]["trainee"], "B");
  EXPECT_TRUE(json::parse(Call("GET", "/api/sessions?station=nowhere", "", token).body).empty());
}

TEST_F(SessionRoutesTest, FullSessionWithUnicodeTrainee) {
  const std::string token = Login();
  auto created =
      Call("POST", "/api/sessions",
           json{{"trainee", kTrainee}, {"task", "menisc, \"left\""}, {"mode", "realistic"}}.dump(),
           token);
  ASSERT_EQ(created.status, 201) << created.body;
  const int64_t id = json::parse(created.body)["id"];
  const std::string base = "/api/sessions/" + std::to_string(id);

  auto started = Call("POST", base + "/start", "", token);
  ASSERT_EQ(started.status, 200) << started.body;
  EXPECT_EQ(json::parse(started.body)["state"], "recording");
  for (int i = 0; i < 50; ++i) {
    core::PoseMessage pose;
    pose.t_us = now_us_ + i * 20'000;
    pose.visible = true;
    pose.tip = Eigen::Vector3d(i, 0, 0);
    pose.rms_mm = 0.2;
    pose.cameras = {"left", "right"};
    service_->OnPose(pose);
  }
  service_->OnBrowserMessage(core::ShotMessage{"ap"});
  now_us_ += 2 * kSecond;
  auto stopped = Call("POST", base + "/stop", "", token);
  ASSERT_EQ(stopped.status, 200) << stopped.body;
  const auto s = json::parse(stopped.body);
  EXPECT_EQ(s["state"], "stopped");
  EXPECT_EQ(s["trainee"], kTrainee);
  EXPECT_EQ(s["mode"], "realistic");
  EXPECT_EQ(s["samples"], 50);
  EXPECT_EQ(s["metrics"]["shots"], 1);
  EXPECT_DOUBLE_EQ(s["metrics"]["duration_s"].get<double>(), 2.0);

  auto list = Call("GET", "/api/sessions", "", token);
  ASSERT_EQ(list.status, 200);
  const auto l = json::parse(list.body);
  ASSERT_EQ(l.size(), 1u);
  EXPECT_EQ(l[0]["trainee"], kTrainee);
  EXPECT_TRUE(l[0]["metrics"].contains("path_length_mm"));

  auto one = Call("GET", base, "", token);
  ASSERT_EQ(one.status, 200);
  EXPECT_TRUE(json::parse(one.body)["calibration"].contains("cameras"));

  auto path = Call("GET", base + "/path", "", token);
  ASSERT_EQ(path.status, 200);
  EXPECT_EQ(path.content_type, "application/json");
  const auto p = json::parse(path.body);
  ASSERT_EQ(p.size(), 50u);
  EXPECT_EQ(p[3]["tip"], json({3.0, 0.0, 0.0}));
  for (const char* key : {"t_us", "tip", "rotation", "rms_mm"}) EXPECT_TRUE(p[0].contains(key));

  auto csv = Call("GET", base + "/path?format=csv", "", token);
  ASSERT_EQ(csv.status, 200);
  EXPECT_EQ(csv.content_type, "text/csv; charset=utf-8");
  EXPECT_EQ(csv.body.rfind("session,trainee,task,t_us,", 0), 0u);
  // The name is quoted with its quotes doubled; the comma stays inside.
  EXPECT_NE(csv.body.find(",\"Zoë \"\"Z\"\" O'Neil, 李\",\"menisc, \"\"left\"\"\","),
            std::string::npos);
  EXPECT_EQ(std::count(csv.body.begin(), csv.body.end(), '\n'), 51);
  bool attachment = false;
  for (const auto& [name, value] : csv.headers) {
    attachment |= name == "Content-Disposition" && value.find(".csv") != std::string::npos;
  }
  EXPECT_TRUE(attachment);
  // The PLUS sequence metafile, named for Slicer's Sequences (.seq.mha).
  auto mha = Call("GET", base + "/path?format=mha", "", token);
  ASSERT_EQ(mha.status, 200);
  EXPECT_EQ(mha.body.rfind("ObjectType = Image\n", 0), 0u);
  EXPECT_NE(mha.body.find("DimSize = 1 1 50\n"), std::string::npos);
  EXPECT_NE(mha.body.find("Seq_Frame0049_ProbeToTrackerTransformStatus = OK\n"), std::string::npos);
  bool seq_mha = false;
  for (const auto& [name, value] : mha.headers) {
    seq_mha |= name == "Content-Disposition" && value.find(".seq.mha") != std::string::npos;
  }
  EXPECT_TRUE(seq_mha);
  EXPECT_EQ(Call("GET", base + "/path?format=xml", "", token).status, 400);
}

// Issue 18: target views set at creation and changed before the stop, shots
// at any C-arm angle, scored on stop (angle error, shots it took).
TEST_F(SessionRoutesTest, TargetViewsAreSetAndScoredOnStop) {
  const std::string token = Login();
  auto created =
      Call("POST", "/api/sessions",
           json{{"trainee", "Bo"},
                {"mode", "realistic"},
                {"target_views", {{{"name", "true AP"}, {"orbital", 0}, {"angular", 0}}}}}
               .dump(),
           token);
  ASSERT_EQ(created.status, 201) << created.body;
  const auto c = json::parse(created.body);
  ASSERT_EQ(c["target_views"].size(), 1u);
  EXPECT_EQ(c["target_views"][0]["tolerance_deg"], 5.0);
  const std::string base = "/api/sessions/" + std::to_string(c["id"].get<int64_t>());
  const std::string views =
      R"({"target_views":[{"name":"true AP","orbital":0,"angular":0,"tolerance_deg":4},
                          {"name":"inlet","orbital":0,"angular":40,"tolerance_deg":5}]})";
  auto put = Call("PUT", base + "/target_views", views, token);
  ASSERT_EQ(put.status, 200) << put.body;
  EXPECT_EQ(json::parse(put.body)["target_views"].size(), 2u);
  EXPECT_EQ(Call("PUT", base + "/target_views", views).status, 401);
  auto bad = Call("PUT", base + "/target_views",
                  R"({"target_views":[{"name":"x","orbital":0,"angular":120}]})", token);
  EXPECT_EQ(bad.status, 400);
  EXPECT_NE(Error(bad).find("target_views[0].angular"), std::string::npos) << bad.body;

  ASSERT_EQ(Call("POST", base + "/start", "", token).status, 200);
  // 12 degrees off AP, then 2 off: AP in 2 shots; the inlet never within 5.
  service_->OnBrowserMessage(core::ShotMessage{"custom", core::CarmAngles{12, 0}});
  service_->OnBrowserMessage(core::ViewMessage{"custom", core::CarmAngles{2, 0}});
  service_->OnBrowserMessage(core::ShotMessage{"custom", core::CarmAngles{2, 0}});
  service_->OnBrowserMessage(core::ShotMessage{"custom", core::CarmAngles{0, 30}});
  now_us_ += 2 * kSecond;
  auto stopped = Call("POST", base + "/stop", "", token);
  ASSERT_EQ(stopped.status, 200) << stopped.body;
  const auto m = json::parse(stopped.body)["metrics"];
  ASSERT_EQ(m["target_views"].size(), 2u) << m.dump();
  EXPECT_EQ(m["target_views"][0]["achieved"], true);
  EXPECT_EQ(m["target_views"][0]["shots"], 2);
  EXPECT_NEAR(m["target_views"][0]["error_deg"].get<double>(), 2.0, 1e-9);
  EXPECT_EQ(m["target_views"][1]["achieved"], false);
  EXPECT_EQ(m["target_views"][1]["shots"], 3);
  EXPECT_NEAR(m["target_views"][1]["error_deg"].get<double>(), 10.0, 1e-9);
  EXPECT_EQ(m["non_preset_shots"], 3);
  // Recorded: no more changes.
  EXPECT_EQ(Call("PUT", base + "/target_views", views, token).status, 409);
}

TEST_F(SessionRoutesTest, BadIdsStatesAndBodies) {
  const std::string token = Login();
  for (const char* bad : {"abc", "0", "-1", "01", "1.5", "99999999999999999999", "1e3"}) {
    SCOPED_TRACE(bad);
    EXPECT_EQ(Call("GET", std::string("/api/sessions/") + bad, "", token).status, 400);
    EXPECT_EQ(Call("POST", std::string("/api/sessions/") + bad + "/start", "", token).status, 400);
  }
  EXPECT_EQ(Call("GET", "/api/sessions/42", "", token).status, 404);
  EXPECT_EQ(Call("POST", "/api/sessions/42/start", "", token).status, 404);
  EXPECT_EQ(Call("POST", "/api/sessions/42/stop", "", token).status, 404);
  EXPECT_EQ(Call("GET", "/api/sessions/42/path", "", token).status, 404);

  EXPECT_EQ(Call("POST", "/api/sessions", "not json", token).status, 400);
  EXPECT_EQ(Call("POST", "/api/sessions", R"({"task":"x"})", token).status, 400);
  EXPECT_EQ(Call("POST", "/api/sessions", R"({"trainee":""})", token).status, 400);
  EXPECT_EQ(Call("POST", "/api/sessions", R"({"trainee":7})", token).status, 400);
  EXPECT_EQ(Call("POST", "/api/sessions", R"({"trainee":"A","task":[1]})", token).status, 400);
  EXPECT_EQ(Call("POST", "/api/sessions", R"({"trainee":"A","mode":"xray"})", token).status, 400);
  EXPECT_EQ(Call("POST", "/api/sessions", "{\"trainee\":\"A\\u0007\"}", token).status, 400);
  auto error = Call("POST", "/api/sessions", R"({"trainee":"A","mode":"xray"})", token);
  EXPECT_NE(Error(error).find("mode"), std::string::npos);

  auto a = Call("POST", "/api/sessions", R"({"trainee":"A"})", token);
  auto b = Call("POST", "/api/sessions", R"({"trainee":"B","task":"t"})", token);
  ASSERT_EQ(a.status, 201);
  ASSERT_EQ(b.status, 201);
  EXPECT_EQ(json::parse(a.body)["mode"], "live");  // the default
  const std::string ia = std::to_string(json::parse(a.body)["id"].get<int64_t>());
  const std::string ib = std::to_string(json::parse(b.body)["id"].get<int64_t>());
  EXPECT_EQ(Call("POST", "/api/sessions/" + ia + "/stop", "", token).status, 409);
  EXPECT_EQ(Call("POST", "/api/sessions/" + ia + "/start", "", token).status, 200);
  EXPECT_EQ(Call("POST", "/api/sessions/" + ia + "/start", "", token).status, 409);
  EXPECT_EQ(Call("POST", "/api/sessions/" + ib + "/start", "", token).status, 409);
  EXPECT_EQ(Call("POST", "/api/sessions/" + ia + "/stop", "", token).status, 200);
  EXPECT_EQ(Call("POST", "/api/sessions/" + ia + "/stop", "", token).status, 409);
  // Wrong method on a known path.
  EXPECT_EQ(Call("DELETE", "/api/sessions/" + ia, "", token).status, 405);
}

}  // namespace
}  // namespace station::server::sessions
