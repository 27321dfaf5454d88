// End-to-end tests of station-server on loopback: real WebSocket agents
// stream a scripted probe path from synthetic cameras, live clients check the
// poses against ground truth; disconnects, bad input, slow clients, shutdown.
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <nlohmann/json.hpp>
#include <random>
#include <thread>

#include "core/io/clock.h"
#include "core/protocol.h"
#include "server/station_server.h"
#include "tests/support/synthetic_rig.h"
#include "tests/support/ws_client.h"

namespace station {
namespace {

using namespace std::chrono_literals;
using server::StationServer;
using server::StationServerOptions;
using testing::WsClient;
using testing::WsConnectOptions;

constexpr char kToken[] = "e2e-test-token-0123";
constexpr double kFps = 100.0;

using core::SystemNowUs;

struct Station {
  explicit Station(int num_cameras, bool filter = false, size_t live_queue = 8) {
    rig = testing::MakeRig(testing::ServerRigOptions(num_cameras));
    StationServerOptions options;
    options.port = 0;
    options.agent_token = kToken;
    options.tracking.sync.fps = kFps;
    options.tracking.estimator.filter = filter;
    options.live_queue_capacity = live_queue;
    options.cameras_period_ms = 200;
    server = std::make_unique<StationServer>(testing::RigCalibration(rig), rig.tool, options);
    auto status = server->Start();
    EXPECT_TRUE(status.ok()) << status.error().message;
  }
  uint16_t port() const { return server->port(); }

  std::unique_ptr<WsClient> Agent(size_t camera) {
    WsConnectOptions o;
    o.target = "/ws/agent";
    o.bearer_token = kToken;
    std::string error;
    auto agent = WsClient::Connect(port(), o, &error);
    EXPECT_TRUE(agent) << error;
    if (!agent) return nullptr;
    const auto& c = rig.cameras[camera];
    agent->Send(core::Encode(core::HelloMessage{c.name(), c.width(), c.height(), kFps, "e2e"}));
    // The server pings right after hello; answer as an agent would.
    auto ping = agent->Next(2s);
    EXPECT_TRUE(ping && ping->find("\"ping\"") != std::string::npos) << (ping ? *ping : "nothing");
    if (ping) {
      auto m = core::ParseServerToAgentMessage(*ping);
      if (m.ok() && std::holds_alternative<core::PingMessage>(*m)) {
        agent->Send(core::Encode(
            core::PongMessage{std::get<core::PingMessage>(*m).server_us, SystemNowUs()}));
      }
    }
    return agent;
  }

  std::unique_ptr<WsClient> Live(bool read = true, int receive_buffer = 0) {
    WsConnectOptions o;
    o.read = read;
    o.receive_buffer_bytes = receive_buffer;
    std::string error;
    auto live = WsClient::Connect(port(), o, &error);
    EXPECT_TRUE(live) << error;
    return live;
  }

  testing::Rig rig;
  std::unique_ptr<StationServer> server;
};

// Poses received until `count` arrived or `timeout` passed (other messages skipped).
std::vector<core::PoseMessage> CollectPoses(WsClient& live, size_t count,
                                            std::chrono::milliseconds timeout) {
  std::vector<core::PoseMessage> poses;
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (poses.size() < count && std::chrono::steady_clock::now() < deadline) {
    auto text = live.Next(50ms);
    if (!text || text->find("\"type\":\"pose\"") == std::string::npos) continue;
    auto pose = core::ParsePoseMessage(*text);
    EXPECT_TRUE(pose.ok()) << *text;
    if (pose.ok()) poses.push_back(*pose);
  }
  return poses;
}

// Streams the scripted path from the given agents at kFps, `frames` frames,
// starting at capture time t0_us. `before_frame(i)` may act mid-run.
void Stream(Station& s, const std::vector<WsClient*>& agents, const std::vector<size_t>& cameras,
            int frames, int64_t t0_us, double noise_px, std::mt19937& rng,
            const std::function<void(int)>& before_frame = {}) {
  const auto start = std::chrono::steady_clock::now();
  const int64_t period_us = static_cast<int64_t>(1e6 / kFps);
  for (int i = 0; i < frames; ++i) {
    if (before_frame) before_frame(i);
    const int64_t t_us = t0_us + i * period_us;
    const auto truth = testing::ScriptedProbePose(s.rig, static_cast<double>(t_us - t0_us) * 1e-6);
    for (size_t a = 0; a < agents.size(); ++a) {
      if (!agents[a]) continue;
      agents[a]->Send(
          core::Encode(testing::ObserveFrame(s.rig, cameras[a], truth, i, t_us, noise_px, rng)));
    }
    std::this_thread::sleep_until(start + std::chrono::microseconds((i + 1) * period_us));
  }
}

double TipError(const Station& s, const core::PoseMessage& pose, int64_t t0_us) {
  const auto truth =
      testing::ScriptedProbePose(s.rig, static_cast<double>(pose.t_us - t0_us) * 1e-6);
  return (pose.tip - truth * s.rig.tool.tip_in_tool).norm();
}

TEST(EndToEnd, LivePosesMatchGroundTruth) {
  const unsigned seed = 2024;
  std::mt19937 rng(seed);
  Station s(2);
  auto live = s.Live();
  auto left = s.Agent(0), right = s.Agent(1);
  ASSERT_TRUE(live && left && right);
  const int64_t t0 = SystemNowUs();
  const int kFrames = 150;
  Stream(s, {left.get(), right.get()}, {0, 1}, kFrames, t0, 0.5, rng);
  auto poses = CollectPoses(*live, kFrames, 3s);
  ASSERT_GE(poses.size(), static_cast<size_t>(kFrames * 0.95)) << "seed " << seed;
  double sum2 = 0;
  int visible = 0;
  for (const auto& p : poses) {
    // A set whose frames arrive over 50 ms apart (an overloaded test host) is
    // posed without one camera, hence invisible; allow a few.
    if (!p.visible) continue;
    ++visible;
    const double e = TipError(s, p, t0);
    sum2 += e * e;
    EXPECT_LT(e, 3.0);
    EXPECT_EQ(p.cameras, (std::vector<std::string>{"left", "right"}));
    EXPECT_GT(p.latency_us, 0);
    EXPECT_LT(p.latency_us, 50'000);
  }
  EXPECT_GE(visible, kFrames * 0.95) << "seed " << seed;
  EXPECT_LE(std::sqrt(sum2 / visible), 1.0) << "seed " << seed;
  // The pong gave a clock offset; REST and metrics see the traffic.
  auto cameras = testing::HttpRequest(s.port(), "GET", "/api/cameras");
  ASSERT_EQ(cameras.status, 200);
  auto j = nlohmann::json::parse(cameras.body);
  ASSERT_EQ(j.size(), 2u);
  EXPECT_EQ(j[0]["name"], "left");
  EXPECT_TRUE(j[0]["connected"].get<bool>());
  EXPECT_EQ(j[0]["frames"], kFrames);
  EXPECT_EQ(j[0]["rms_px"], 0.25);
  EXPECT_LT(std::abs(j[0]["clock_offset_us"].get<int64_t>()), 100'000);
  auto metrics = testing::HttpRequest(s.port(), "GET", "/metrics");
  EXPECT_EQ(metrics.status, 200);
  EXPECT_NE(metrics.body.find("station_frames_in_total " + std::to_string(2 * kFrames)),
            std::string::npos);
  EXPECT_NE(metrics.body.find("station_pose_latency_us_count"), std::string::npos);
  auto health = testing::HttpRequest(s.port(), "GET", "/api/health");
  EXPECT_EQ(health.status, 200);
  EXPECT_EQ(nlohmann::json::parse(health.body)["status"], "ok");
  auto missing = testing::HttpRequest(s.port(), "GET", "/api/nope");
  EXPECT_EQ(missing.status, 404);
  EXPECT_TRUE(nlohmann::json::parse(missing.body).contains("error"));
}

// Two tools sharing the four colour classes (spec section 6): one pose per
// tool per instant, `tool` naming it, each on its own ground truth.
TEST(EndToEnd, TwoToolsSharingColoursArePosedEach) {
  const unsigned seed = 77;
  std::mt19937 rng(seed);
  Station s(2, false, 64);
  const std::vector<core::ToolDefinition> tools{s.rig.tool, core::DemoScope()};
  s.server->SetTools(tools);
  auto live = s.Live();
  auto left = s.Agent(0), right = s.Agent(1);
  ASSERT_TRUE(live && left && right);
  const int64_t t0 = SystemNowUs();
  const int kFrames = 100;
  const int64_t period_us = static_cast<int64_t>(1e6 / kFps);
  auto truth_at = [&](int64_t t_us) {
    const double t_s = static_cast<double>(t_us - t0) * 1e-6;
    const Eigen::Matrix3d up =
        Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitX()).toRotationMatrix();
    return std::vector<core::RigidTransform>{
        testing::ScriptedProbePose(s.rig, t_s),
        core::RigidTransform{up, s.rig.workspace_centre + Eigen::Vector3d(-160 + 100 * t_s, 0, 0)}};
  };
  const auto start = std::chrono::steady_clock::now();
  for (int i = 0; i < kFrames; ++i) {
    const int64_t t_us = t0 + i * period_us;
    const auto truth = truth_at(t_us);
    left->Send(core::Encode(testing::ObserveTools(s.rig, 0, tools, truth, i, t_us, 0.5, rng)));
    right->Send(core::Encode(testing::ObserveTools(s.rig, 1, tools, truth, i, t_us, 0.5, rng)));
    std::this_thread::sleep_until(start + std::chrono::microseconds((i + 1) * period_us));
  }
  const auto poses = CollectPoses(*live, 2 * kFrames, 3s);
  ASSERT_GE(poses.size(), static_cast<size_t>(2 * kFrames * 0.95)) << "seed " << seed;
  std::map<std::string, int> visible;
  for (const auto& p : poses) {
    ASSERT_TRUE(p.tool == "probe" || p.tool == "scope") << p.tool;
    if (!p.visible) continue;
    const size_t t = p.tool == "probe" ? 0 : 1;
    ++visible[p.tool];
    EXPECT_LT((p.tip - truth_at(p.t_us)[t] * tools[t].tip_in_tool).norm(), 3.0) << p.tool;
  }
  EXPECT_GE(visible["probe"], kFrames * 0.9) << "seed " << seed;
  EXPECT_GE(visible["scope"], kFrames * 0.9) << "seed " << seed;
  EXPECT_EQ(s.server->tools().size(), 2u);
}

TEST(EndToEnd, TrackingContinuesWhenACameraDisconnects) {
  const unsigned seed = 77;
  std::mt19937 rng(seed);
  Station s(3);
  auto live = s.Live();
  std::vector<std::unique_ptr<WsClient>> agents;
  for (size_t c = 0; c < 3; ++c) agents.push_back(s.Agent(c));
  ASSERT_TRUE(live && agents[0] && agents[1] && agents[2]);
  const int64_t t0 = SystemNowUs();
  const int kFrames = 120;
  std::vector<WsClient*> raw = {agents[0].get(), agents[1].get(), agents[2].get()};
  int64_t disconnect_t = 0;
  Stream(s, raw, {0, 1, 2}, kFrames, t0, 0.5, rng, [&](int i) {
    if (i == kFrames / 2) {
      agents[2]->Close();
      raw[2] = nullptr;
      disconnect_t = t0 + i * static_cast<int64_t>(1e6 / kFps);
    }
  });
  auto poses = CollectPoses(*live, kFrames, 3s);
  ASSERT_GE(poses.size(), static_cast<size_t>(kFrames * 0.9)) << "seed " << seed;
  int before = 0, after = 0, visible = 0;
  for (const auto& p : poses) {
    if (!p.visible) continue;
    ++visible;
    EXPECT_LT(TipError(s, p, t0), 3.0);
    if (p.t_us < disconnect_t - 20'000 && p.cameras.size() == 3) ++before;
    if (p.t_us > disconnect_t + 20'000) {
      EXPECT_EQ(p.cameras, (std::vector<std::string>{"cam0", "cam1"}));
      ++after;
    }
  }
  EXPECT_GE(visible, kFrames * 0.9) << "seed " << seed;
  EXPECT_GT(before, kFrames / 3);
  EXPECT_GT(after, kFrames / 3);
  // Sets after the disconnect were not held back waiting for the lost camera.
  const auto j = nlohmann::json::parse(testing::HttpRequest(s.port(), "GET", "/api/cameras").body);
  EXPECT_FALSE(j[2]["connected"].get<bool>());
}

bool IsError(const std::optional<std::string>& m) {
  return m && m->find("\"type\":\"error\"") != std::string::npos;
}

// The next message that is not a ping (pings come every second regardless).
std::optional<std::string> NextNonPing(WsClient& client, std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < deadline) {
    auto m = client.Next(50ms);
    if (m && m->find("\"type\":\"ping\"") == std::string::npos) return m;
  }
  return std::nullopt;
}

TEST(EndToEnd, BadInputGetsErrorsAndNothingElseBreaks) {
  std::mt19937 rng(1);
  Station s(2);
  // Unauthenticated upgrades: 401 and no WebSocket.
  for (const std::string& token : {std::string(), std::string("wrong-token-value")}) {
    WsConnectOptions o;
    o.target = "/ws/agent";
    o.bearer_token = token;
    std::string error;
    int status = 0;
    EXPECT_FALSE(WsClient::Connect(s.port(), o, &error, &status));
    EXPECT_EQ(status, 401) << error;
  }
  WsConnectOptions query;
  query.target = std::string("/ws/agent?token=") + kToken;
  auto by_query = WsClient::Connect(s.port(), query);
  ASSERT_TRUE(by_query);

  auto live = s.Live();
  auto agent = s.Agent(0);
  auto other = s.Agent(1);
  ASSERT_TRUE(live && agent && other);
  // Frame before hello, on a fresh connection.
  by_query->Send(R"({"type":"frame","camera":"left","seq":1,"t_us":5,"markers":[]})");
  EXPECT_TRUE(IsError(NextNonPing(*by_query, 2s)));
  by_query->Send(R"({"type":"hello","camera":"nope","width":1920,"height":1080})");
  EXPECT_TRUE(IsError(NextNonPing(*by_query, 2s)));
  by_query->Send(R"({"type":"hello","camera":"left","width":640,"height":480})");
  EXPECT_TRUE(IsError(NextNonPing(*by_query, 2s)));

  const std::vector<std::string> bad = {
      "{not json",
      R"({"type":"frame","camera":"left","seq":1,"t_us":5,"markers":[{"id":1,"u":1e999,"v":3,"area":1}]})",
      R"({"type":"frame","camera":"left","seq":1,"t_us":5,"markers":[{"id":1,"u":NaN,"v":3,"area":1}]})",
      R"({"type":"frame","camera":"left","seq":1,"t_us":5,"markers":[{"id":1,"u":2500,"v":3,"area":1}]})",
      R"({"type":"frame","camera":"left","seq":1,"t_us":5,"markers":[{"id":1,"u":25,"v":3,"area":-1}]})",
      R"({"type":"frame","camera":"right","seq":1,"t_us":5,"markers":[]})",
      R"({"type":"hello","camera":"left","width":1920,"height":1080})",
      R"({"type":"what"})",
      std::string(70 * 1024, ' ') + "{}",
  };
  for (const auto& m : bad) {
    agent->Send(m);
    auto reply = NextNonPing(*agent, 2s);
    EXPECT_TRUE(IsError(reply)) << m.substr(0, 80) << " -> " << (reply ? *reply : "nothing");
  }
  // Both agents still stream and poses still come.
  const int64_t t0 = SystemNowUs();
  Stream(s, {agent.get(), other.get()}, {0, 1}, 20, t0, 0.0, rng);
  auto poses = CollectPoses(*live, 20, 2s);
  EXPECT_GE(poses.size(), 18u);
  EXPECT_GE(std::count_if(poses.begin(), poses.end(), [](const auto& p) { return p.visible; }), 18);
  // The hello for a camera the calibration lacks is answered (with why it is
  // not tracked) but not refused: set-up captures record it (docs/setup.md).
  EXPECT_GE(s.server->metrics().frames_rejected.load(), static_cast<int64_t>(bad.size() + 2));
  // A live client's malformed message gets an error too.
  live->Send("{\"type\":\"view\"}");
  bool got_error = false;
  for (int i = 0; i < 50 && !got_error; ++i) got_error = IsError(live->Next(100ms));
  EXPECT_TRUE(got_error);
}

// One frame stamped a minute ahead (an agent clock not yet corrected) is
// refused with a reason; the frames after it are tracked as before.
TEST(EndToEnd, RefusesAFrameStampedFarAheadAndTracksOn) {
  Station s(2);
  std::mt19937 rng(5);
  auto live = s.Live();
  auto agent = s.Agent(0);
  auto other = s.Agent(1);
  ASSERT_TRUE(live && agent && other);
  core::FrameMessage ahead;
  ahead.camera = "left";
  ahead.seq = 1;
  ahead.t_us = SystemNowUs() + 60'000'000;
  agent->Send(core::Encode(ahead));
  auto reply = NextNonPing(*agent, 2s);
  ASSERT_TRUE(IsError(reply)) << (reply ? *reply : "nothing");
  EXPECT_NE(reply->find("ahead of the server's clock"), std::string::npos) << *reply;
  EXPECT_EQ(s.server->metrics().frames_clock_refused.load(), 1);
  Stream(s, {agent.get(), other.get()}, {0, 1}, 20, SystemNowUs(), 0.0, rng);
  auto poses = CollectPoses(*live, 20, 2s);
  EXPECT_GE(std::count_if(poses.begin(), poses.end(), [](const auto& p) { return p.visible; }), 18);
}

TEST(EndToEnd, ANewConnectionForACameraReplacesTheOld) {
  Station s(2);
  auto first = s.Agent(0);
  ASSERT_TRUE(first);
  auto second = s.Agent(0);
  ASSERT_TRUE(second);
  EXPECT_EQ(first->WaitClosed(2s), 1008);  // policy violation: replaced
  const auto j = nlohmann::json::parse(testing::HttpRequest(s.port(), "GET", "/api/cameras").body);
  EXPECT_TRUE(j[0]["connected"].get<bool>());
}

TEST(EndToEnd, AnAgentPreviewIsServedForTheDashboard) {
  Station s(2);
  auto agent = s.Agent(0);
  ASSERT_TRUE(agent);
  auto cameras = [&] {
    return nlohmann::json::parse(testing::HttpRequest(s.port(), "GET", "/api/cameras").body);
  };
  EXPECT_TRUE(cameras()[0]["preview_url"].is_null());
  // Previews are for instructors (this server has no accounts: nobody is
  // one); served with a token in live_limits_test.
  EXPECT_EQ(testing::HttpRequest(s.port(), "GET", "/api/cameras/left/preview.jpg").status, 401);
  EXPECT_EQ(testing::HttpRequest(s.port(), "GET", "/api/cameras/nope/preview.jpg").status, 404);
  // Bad previews: another camera's, not base64, not a JPEG.
  for (
      const std::string& bad :
      {std::string(
           R"({"type":"preview","camera":"right","seq":1,"width":4,"height":3,"jpeg_base64":"/9j/4AAQSkZJRgAB"})"),
       std::string(
           R"({"type":"preview","camera":"left","seq":1,"width":4,"height":3,"jpeg_base64":"/9j/4AA*SkZJRgAB"})"),
       std::string(
           R"({"type":"preview","camera":"left","seq":1,"width":4,"height":3,"jpeg_base64":"iVBORw0KGgoAAAAN"})")}) {
    agent->Send(bad);
    EXPECT_TRUE(IsError(NextNonPing(*agent, 2s))) << bad;
  }
  // "/9j/4AAQSkZJRgAB" is the base64 of a JPEG/JFIF file's first 12 bytes.
  agent->Send(
      R"({"type":"preview","camera":"left","seq":7,"width":4,"height":3,"jpeg_base64":"/9j/4AAQSkZJRgAB"})");
  for (int i = 0; i < 50 && cameras()[0]["preview_url"].is_null(); ++i)
    std::this_thread::sleep_for(20ms);
  EXPECT_EQ(cameras()[0]["preview_url"], "/api/cameras/left/preview.jpg");
  EXPECT_EQ(testing::HttpRequest(s.port(), "GET", "/api/cameras/left/preview.jpg").status, 401);
  EXPECT_TRUE(cameras()[0]["calibration_card"].is_null());  // this rig has no card
  EXPECT_TRUE(cameras()[1]["preview_url"].is_null());
}

TEST(EndToEnd, ASlowClientDoesNotDelayAFastOne) {
  std::mt19937 rng(3);
  Station s(2, false, 4);
  auto slow = s.Live(/*read=*/false, /*receive_buffer=*/4096);
  auto fast = s.Live();
  auto left = s.Agent(0), right = s.Agent(1);
  ASSERT_TRUE(slow && fast && left && right);
  const int64_t t0 = SystemNowUs();
  const int kFrames = 300;
  // Markers-heavy poses at 100 Hz for 3 s: far more than a 4 KiB window holds.
  Stream(s, {left.get(), right.get()}, {0, 1}, kFrames, t0, 0.3, rng);
  auto poses = CollectPoses(*fast, kFrames, 2s);
  EXPECT_GE(poses.size(), static_cast<size_t>(kFrames * 0.95));
  int64_t worst = 0;
  for (const auto& p : poses) worst = std::max(worst, p.latency_us);
  EXPECT_LT(worst, 50'000);
  EXPECT_GT(s.server->metrics().live_dropped.load(), 0) << "the slow client never filled its queue";
}

TEST(EndToEnd, ShutdownSendsCloseFrames) {
  Station s(2);
  auto live = s.Live();
  auto agent = s.Agent(0);
  ASSERT_TRUE(live && agent);
  const auto start = std::chrono::steady_clock::now();
  s.server->Stop();
  EXPECT_LT(std::chrono::steady_clock::now() - start, 2s);
  EXPECT_EQ(live->WaitClosed(2s), 1001);  // going away
  EXPECT_EQ(agent->WaitClosed(2s), 1001);
  // Nothing listens any more.
  EXPECT_EQ(testing::HttpRequest(s.port(), "GET", "/api/health").status, 0);
}

}  // namespace
}  // namespace station
