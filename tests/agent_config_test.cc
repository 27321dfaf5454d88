// Colour tuning across the real link: a pi-agent (RunAgent on a sim: source)
// and a StationServer on loopback. The agent reports its config after hello;
// a pushed config is refused with the field named or applied, saved and
// kept across a restart of the agent; pushes to no agent, an unknown camera
// or an agent that never answers end with a clear error.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <thread>

#include "core/io/file_io.h"
#include "pi-agent/agent_runner.h"
#include "pi-agent/marker_config.h"
#include "server/station_server.h"
#include "tests/support/ws_client.h"

namespace station {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using nlohmann::json;

constexpr char kToken[] = "agent-config-test-token";

struct Server {
  Server() {
    server::StationServerOptions options;
    options.port = 0;
    options.agent_token = kToken;
    // No cameras: the set-up state, any agent's camera is admitted.
    srv =
        std::make_unique<server::StationServer>(core::Calibration{}, core::ThesisProbe(), options);
    const auto st = srv->Start();
    EXPECT_TRUE(st.ok()) << st.error().message;
  }
  std::unique_ptr<server::StationServer> srv;
};

// RunAgent on its own thread until destroyed.
struct Agent {
  Agent(uint16_t port, const std::string& config) {
    options.server = "ws://127.0.0.1:" + std::to_string(port);
    options.token = kToken;
    options.camera = "left";
    options.source = "sim:width=320,height=240,fps=20";
    options.config = config;
    thread = std::thread([this] { result = agent::RunAgent(options, stop); });
  }
  ~Agent() {
    stop = true;
    thread.join();
  }
  agent::AgentOptions options;
  std::atomic<bool> stop{false};
  core::Result<agent::AgentStats> result = core::Fail("not run");
  std::thread thread;
};

// Waits for the agent's report of its config.
std::optional<server::net::ReportedConfig> WaitReported(server::StationServer& srv,
                                                        std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < deadline) {
    auto r = srv.ReportedConfig("left");
    if (r.ok() && *r) return **r;
    std::this_thread::sleep_for(20ms);
  }
  return std::nullopt;
}

class AgentConfigTest : public ::testing::Test {
 protected:
  AgentConfigTest()
      : dir_(fs::temp_directory_path() /
             ("agent_config_" + std::to_string(::getpid()) + "_" +
              ::testing::UnitTest::GetInstance()->current_test_info()->name())) {
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    path_ = (dir_ / "markers.json").string();
    std::ofstream(path_) << R"({"markers":[{"id":4,"name":"red","h":[100,110]}]})";
  }
  ~AgentConfigTest() override { fs::remove_all(dir_); }
  fs::path dir_;
  std::string path_;
};

TEST_F(AgentConfigTest, APushIsValidatedAppliedSavedAndKeptAcrossARestart) {
  Server s;
  {
    Agent a(s.srv->port(), path_);
    auto reported = WaitReported(*s.srv, 5s);
    ASSERT_TRUE(reported) << "the agent did not report its config";
    EXPECT_TRUE(reported->persisted);
    auto file = agent::MarkerConfigFromJson(reported->config, "reported");
    ASSERT_TRUE(file.ok()) << file.error().message;
    EXPECT_EQ(file->Find(4)->h_min, 100);

    auto bad =
        s.srv->PushConfig("left", json::parse(R"({"markers":[{"id":4,"h":[170,200]}]})"), 3000ms);
    ASSERT_FALSE(bad.ok());
    EXPECT_EQ(bad.error().code, core::ErrorCode::kInvalidArgument);
    EXPECT_NE(bad.error().message.find("markers[0].h"), std::string::npos) << bad.error().message;

    auto good = s.srv->PushConfig(
        "left", json::parse(R"({"markers":[{"id":4,"h":[172,6],"s":[100,255]}]})"), 3000ms);
    ASSERT_TRUE(good.ok()) << good.error().message;
    auto applied = agent::MarkerConfigFromJson(good->config, "answer");
    ASSERT_TRUE(applied.ok());
    EXPECT_EQ(applied->Find(4)->h_min, 172);
    EXPECT_EQ(applied->Find(4)->s_min, 100);
    EXPECT_EQ(applied->Find(1)->h_min, 45);  // a default marker, not named: kept
    // GET's source follows the answer.
    EXPECT_EQ((**s.srv->ReportedConfig("left")).config, good->config);
    EXPECT_TRUE(fs::exists(path_ + ".last-good"));
  }
  // The agent went away: nothing reported, pushes find no agent.
  for (int i = 0; i < 100 && (s.srv->AgentConnected("left") || *s.srv->ReportedConfig("left"));
       ++i) {
    std::this_thread::sleep_for(20ms);
  }
  EXPECT_FALSE(s.srv->AgentConnected("left"));
  EXPECT_FALSE(*s.srv->ReportedConfig("left"));
  auto offline = s.srv->PushConfig("left", json::parse(R"({"max_per_id":2})"), 500ms);
  ASSERT_FALSE(offline.ok());
  EXPECT_EQ(offline.error().code, core::ErrorCode::kUnavailable);
  EXPECT_EQ(s.srv->PushConfig("nope", json::object(), 500ms).error().code,
            core::ErrorCode::kNotFound);

  // Restarted, the agent loads what was pushed.
  Agent again(s.srv->port(), path_);
  auto reported = WaitReported(*s.srv, 5s);
  ASSERT_TRUE(reported);
  auto restored = agent::MarkerConfigFromJson(reported->config, "reported");
  ASSERT_TRUE(restored.ok());
  EXPECT_EQ(restored->Find(4)->h_min, 172);
  EXPECT_EQ(restored->Find(4)->h_max, 6);
}

TEST_F(AgentConfigTest, AnAgentThatNeverAnswersTimesOut) {
  Server s;
  testing::WsConnectOptions o;
  o.target = "/ws/agent";
  o.bearer_token = kToken;
  auto old_agent = testing::WsClient::Connect(s.srv->port(), o);
  ASSERT_TRUE(old_agent);
  old_agent->Send(core::Encode(core::HelloMessage{"left", 320, 240, 20, "old-agent/0.9"}));
  for (int i = 0; i < 100 && !s.srv->AgentConnected("left"); ++i) std::this_thread::sleep_for(20ms);
  auto r = s.srv->PushConfig("left", json::parse(R"({"max_per_id":2})"), 300ms);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().code, core::ErrorCode::kUnavailable);
  EXPECT_NE(r.error().message.find("did not answer"), std::string::npos) << r.error().message;
  // What it received carries the request id its answer would echo.
  bool saw_config = false;
  while (auto text = old_agent->Next(200ms)) {
    auto m = core::ParseServerToAgentMessage(*text);
    if (m.ok() && std::holds_alternative<core::ConfigMessage>(*m)) {
      saw_config = std::get<core::ConfigMessage>(*m).body.value("request", "") != "";
    }
  }
  EXPECT_TRUE(saw_config);
}

}  // namespace
}  // namespace station
