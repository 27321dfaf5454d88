// End-to-end test of sessions on a real station server over loopback:
// HTTP login and session control, agents streaming the scripted probe path,
// a live client's view change and the session events, the recorded path
// (JSON and CSV) and the per-address login limit.
#include <gtest/gtest.h>

#include <chrono>
#include <nlohmann/json.hpp>
#include <random>
#include <thread>

#include "core/protocol.h"
#include "server/sessions/sessions_module.h"
#include "server/sessions/test_util.h"
#include "server/station_server.h"
#include "tests/support/server_rig.h"
#include "tests/support/ws_client.h"

namespace station::sessions {
namespace {

using namespace std::chrono_literals;
using nlohmann::json;
using station::testing::HttpRequest;
using station::testing::WsClient;
using station::testing::WsConnectOptions;

constexpr char kAgentToken[] = "sessions-e2e-token-42";
constexpr double kFps = 100.0;

struct Station {
  Station() {
    station::testing::ServerRigOptions rig_options;
    rig_options.num_cameras = 2;
    rig = station::testing::MakeServerRig(rig_options);
    SessionsModuleOptions module_options;
    module_options.accounts.hash = PasswordHashOptions::Minimum();
    module_options.service.recorder.flush_period_ms = 20;
    auto opened = SessionsModule::Open(
        dir.path(),
        [] {
          return SessionSetup{R"({"cameras":["left","right"]})", "", {}};
        },
        module_options);
    STATION_CHECK(opened.ok(), opened.ok() ? "" : opened.error().message);
    module = std::move(opened).value();
    STATION_CHECK(module->accounts().CreateInstructor("ann", "tibia-fibula-42").ok(), "user");
    server::StationServerOptions options;
    options.port = 0;
    options.agent_token = kAgentToken;
    options.tracking.sync.fps = kFps;
    server = std::make_unique<server::StationServer>(station::testing::ServerRigCalibration(rig),
                                                     rig.tool, options);
    module->Attach(*server);
    auto status = server->Start();
    STATION_CHECK(status.ok(), status.ok() ? "" : status.error().message);
  }
  ~Station() {
    module->Detach();
    server->Stop();
  }
  uint16_t port() const { return server->port(); }

  std::unique_ptr<WsClient> Agent(size_t camera) {
    WsConnectOptions o;
    o.target = "/ws/agent";
    o.bearer_token = kAgentToken;
    auto agent = WsClient::Connect(port(), o);
    if (!agent) return nullptr;
    const auto& c = rig.cameras[camera];
    agent->Send(core::Encode(core::HelloMessage{c.name(), c.width(), c.height(), kFps, "e2e"}));
    auto ping = agent->Next(2s);  // answered as an agent would
    if (ping) {
      auto m = core::ParseServerToAgentMessage(*ping);
      if (m.ok() && std::holds_alternative<core::PingMessage>(*m)) {
        agent->Send(core::Encode(
            core::PongMessage{std::get<core::PingMessage>(*m).server_us, SystemNowUs()}));
      }
    }
    return agent;
  }

  station::testing::HttpResult Call(const std::string& method, const std::string& target,
                                    const std::string& token = "", const std::string& body = "") {
    std::map<std::string, std::string> headers;
    if (!token.empty()) headers["Authorization"] = "Bearer " + token;
    if (!body.empty()) headers["Content-Type"] = "application/json";
    return HttpRequest(port(), method, target, headers, body);
  }

  testing::TempDir dir;
  station::testing::ServerRig rig;
  std::unique_ptr<SessionsModule> module;
  std::unique_ptr<server::StationServer> server;
};

// The next `{"type":"session"}` message on `live` (poses and status skipped).
std::optional<json> NextSessionEvent(WsClient& live, std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < deadline) {
    auto text = live.Next(50ms);
    if (!text || text->find("\"type\":\"session\"") == std::string::npos) continue;
    return json::parse(*text);
  }
  return std::nullopt;
}

TEST(SessionsEndToEnd, RecordsALiveSessionOverHttpAndWebSockets) {
  Station s;
  const std::string trainee = "Zoë \"Z\" O'Neil, 李";
  EXPECT_EQ(s.Call("GET", "/api/sessions").status, 401);
  auto login = s.Call("POST", "/api/login", "", R"({"user":"ann","password":"tibia-fibula-42"})");
  ASSERT_EQ(login.status, 200) << login.body;
  const std::string token = json::parse(login.body)["token"];
  auto created =
      s.Call("POST", "/api/sessions", token, json{{"trainee", trainee}, {"task", "knee"}}.dump());
  ASSERT_EQ(created.status, 201) << created.body;
  const int64_t id = json::parse(created.body)["id"];
  const std::string base = "/api/sessions/" + std::to_string(id);

  auto live = WsClient::Connect(s.port(), WsConnectOptions{});
  auto left = s.Agent(0), right = s.Agent(1);
  ASSERT_TRUE(live && left && right);
  live->Send(R"({"type":"view","id":"ap"})");
  std::this_thread::sleep_for(100ms);  // the view reaches the server before start
  ASSERT_EQ(s.Call("POST", base + "/start", token).status, 200);
  auto started = NextSessionEvent(*live, 2s);
  ASSERT_TRUE(started.has_value());
  EXPECT_EQ((*started)["event"], "started");
  EXPECT_EQ((*started)["trainee"], trainee);
  EXPECT_EQ((*started)["initial_view"], "ap");

  std::mt19937 rng(7);
  const int64_t t0 = SystemNowUs();
  const int kFrames = 100;
  const auto begin = std::chrono::steady_clock::now();
  for (int i = 0; i < kFrames; ++i) {
    const int64_t t_us = t0 + i * 10'000;
    const auto truth = station::testing::ScriptedProbePose(s.rig, (t_us - t0) * 1e-6);
    left->Send(core::Encode(station::testing::ObserveFrame(s.rig, 0, truth, i, t_us, 0.3, rng)));
    right->Send(core::Encode(station::testing::ObserveFrame(s.rig, 1, truth, i, t_us, 0.3, rng)));
    if (i == kFrames / 2) live->Send(R"({"type":"view","id":"lat"})");
    std::this_thread::sleep_until(begin + std::chrono::microseconds((i + 1) * 10'000));
  }
  std::this_thread::sleep_for(200ms);  // the last sets are posed
  auto stopped = s.Call("POST", base + "/stop", token);
  ASSERT_EQ(stopped.status, 200) << stopped.body;
  const auto session = json::parse(stopped.body);
  EXPECT_GE(session["samples"].get<int>(), kFrames * 9 / 10);
  EXPECT_EQ(session["metrics"]["view_changes"], 1);
  EXPECT_EQ(session["metrics"]["shots"], 1);
  EXPECT_GT(session["metrics"]["path_length_mm"].get<double>(), 0.0);
  auto stop_event = NextSessionEvent(*live, 2s);
  ASSERT_TRUE(stop_event.has_value());
  EXPECT_EQ((*stop_event)["event"], "stopped");

  // The path follows the scripted probe.
  auto path = s.Call("GET", base + "/path", token);
  ASSERT_EQ(path.status, 200);
  const auto samples = json::parse(path.body);
  ASSERT_GE(samples.size(), static_cast<size_t>(kFrames * 9 / 10));
  for (const auto& p : samples) {
    const auto truth =
        station::testing::ScriptedProbePose(s.rig, (p["t_us"].get<int64_t>() - t0) * 1e-6);
    const Eigen::Vector3d tip_true = truth * s.rig.tool.tip_in_tool;
    const Eigen::Vector3d tip(p["tip"][0], p["tip"][1], p["tip"][2]);
    EXPECT_LT((tip - tip_true).norm(), 5.0);
  }
  auto csv = s.Call("GET", base + "/path?format=csv", token);
  ASSERT_EQ(csv.status, 200);
  EXPECT_EQ(csv.content_type, "text/csv; charset=utf-8");
  EXPECT_NE(csv.body.find("\"Zoë \"\"Z\"\" O'Neil, 李\""), std::string::npos);
  auto list = s.Call("GET", "/api/sessions", token);
  ASSERT_EQ(list.status, 200);
  EXPECT_EQ(json::parse(list.body)[0]["trainee"], trainee);
}

TEST(SessionsEndToEnd, LimitsLoginsPerAddress) {
  Station s;
  // Five wrong guesses at different names from 127.0.0.1 lock the address.
  for (int i = 0; i < 5; ++i) {
    auto r = s.Call("POST", "/api/login", "",
                    json{{"user", "guess" + std::to_string(i)}, {"password", "x"}}.dump());
    EXPECT_EQ(r.status, 401);
  }
  auto limited = s.Call("POST", "/api/login", "", R"({"user":"ann","password":"tibia-fibula-42"})");
  EXPECT_EQ(limited.status, 429);
  EXPECT_TRUE(json::parse(limited.body).contains("error"));
}

}  // namespace
}  // namespace station::sessions
