// The OpenIGTLink stream end to end (issue 16): real WebSocket agents stream
// a scripted probe path, and an OpenIGTLink client built on the library
// receives each pose that /ws/live shows, the tip frame, the not-tracked
// status while the probe is out of view; a stalled client delays nobody.
#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <map>
#include <random>
#include <thread>

#include "core/io/clock.h"
#include "core/protocol.h"
#include "server/igtl/igtl_messages.h"
#include "server/igtl/igtl_server.h"
#include "server/igtl/station_link.h"
#include "server/igtl/testing/igtl_test_client.h"
#include "server/station_server.h"
#include "tests/support/synthetic_rig.h"
#include "tests/support/ws_client.h"

namespace station {
namespace {

using namespace std::chrono_literals;
using server::igtl::testing::IgtlTestClient;
using server::igtl::testing::Received;

constexpr char kToken[] = "igtl-e2e-token-0123";
constexpr double kFps = 100.0;

struct Station {
  Station() {
    rig = testing::MakeRig(testing::ServerRigOptions(2));
    server::StationServerOptions options;
    options.port = 0;
    options.agent_token = kToken;
    options.tracking.sync.fps = kFps;
    options.tracking.estimator.filter = false;
    options.cameras_period_ms = 200;
    server::igtl::IgtlServerOptions igtl_options;
    igtl_options.port = 0;
    igtl_options.max_hz = 0;  // every pose, to match /ws/live one by one
    igtl_options.queue_capacity = 8;
    auto started = server::igtl::IgtlServer::Start(igtl_options);
    EXPECT_TRUE(started.ok()) << started.error().message;
    igtl = std::move(started).value();
    station =
        std::make_unique<server::StationServer>(testing::RigCalibration(rig), rig.tool, options);
    server::igtl::StreamPoses(*station, *igtl);
    auto status = station->Start();
    EXPECT_TRUE(status.ok()) << status.error().message;
  }

  std::unique_ptr<testing::WsClient> Agent(size_t camera) {
    testing::WsConnectOptions o;
    o.target = "/ws/agent";
    o.bearer_token = kToken;
    auto agent = testing::WsClient::Connect(station->port(), o);
    EXPECT_TRUE(agent);
    if (!agent) return nullptr;
    const auto& c = rig.cameras[camera];
    agent->Send(core::Encode(core::HelloMessage{c.name(), c.width(), c.height(), kFps, "e2e"}));
    auto ping = agent->Next(2s);
    if (ping) {
      auto m = core::ParseServerToAgentMessage(*ping);
      if (m.ok() && std::holds_alternative<core::PingMessage>(*m)) {
        agent->Send(core::Encode(
            core::PongMessage{std::get<core::PingMessage>(*m).server_us, core::SystemNowUs()}));
      }
    }
    return agent;
  }

  testing::Rig rig;
  std::unique_ptr<server::igtl::IgtlServer> igtl;  // outlives the station's tracking thread
  std::unique_ptr<server::StationServer> station;
};

// A TCP client that connects and never reads, with a tiny receive buffer.
int StalledClient(uint16_t port) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  int bytes = 1024;
  ::setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &bytes, sizeof bytes);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(port);
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  EXPECT_EQ(::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr), 0);
  return fd;
}

// Streams the scripted path at kFps; frames in [hide_from, hide_to) show no
// markers (the probe out of view).
void Stream(Station& s, testing::WsClient& left, testing::WsClient& right, int frames,
            int64_t t0_us, int hide_from, int hide_to, std::mt19937& rng) {
  const auto start = std::chrono::steady_clock::now();
  const auto period_us = static_cast<int64_t>(1e6 / kFps);
  for (int i = 0; i < frames; ++i) {
    const int64_t t_us = t0_us + i * period_us;
    const auto truth = testing::ScriptedProbePose(s.rig, static_cast<double>(i) / kFps);
    for (size_t c = 0; c < 2; ++c) {
      auto frame = testing::ObserveFrame(s.rig, c, truth, i, t_us, 0.3, rng);
      if (i >= hide_from && i < hide_to) frame.markers.clear();
      (c == 0 ? left : right).Send(core::Encode(frame));
    }
    std::this_thread::sleep_until(start + std::chrono::microseconds((i + 1) * period_us));
  }
}

TEST(IgtlEndToEnd, EachLivePoseArrivesAsTransformsWithItsCaptureTime) {
  const unsigned seed = 16;
  std::mt19937 rng(seed);
  Station s;
  auto live = testing::WsClient::Connect(s.station->port(), {});
  auto client = IgtlTestClient::Connect(s.igtl->port());
  const int stalled = StalledClient(s.igtl->port());
  auto left = s.Agent(0), right = s.Agent(1);
  ASSERT_TRUE(live && client && left && right);
  // Read the OpenIGTLink stream while the agents stream.
  std::vector<Received> received;
  std::thread reader([&] {
    while (auto m = client->Next(1500)) received.push_back(*m);
  });
  const int kFrames = 300, kHideFrom = 120, kHideTo = 160;
  Stream(s, *left, *right, kFrames, core::SystemNowUs(), kHideFrom, kHideTo, rng);
  // Poses until none came for a second (`cameras` status keeps coming).
  std::vector<core::PoseMessage> poses;
  auto last_pose = std::chrono::steady_clock::now();
  while (std::chrono::steady_clock::now() - last_pose < 1s) {
    auto text = live->Next(100ms);
    if (!text || text->find("\"type\":\"pose\"") == std::string::npos) continue;
    auto pose = core::ParsePoseMessage(*text);
    ASSERT_TRUE(pose.ok()) << *text;
    poses.push_back(*pose);
    last_pose = std::chrono::steady_clock::now();
  }
  reader.join();
  ::close(stalled);

  std::map<std::pair<std::string, int64_t>, Received> by_name_and_time;
  for (const auto& m : received) {
    EXPECT_NE(m.type, "BAD_CRC");
    if (m.type == "TRANSFORM") by_name_and_time[{m.device, m.t_us}] = m;
  }
  int visible = 0, matched = 0, invisible = 0;
  int64_t worst_latency_us = 0;
  for (const auto& p : poses) {
    worst_latency_us = std::max(worst_latency_us, p.latency_us);
    if (!p.visible) {
      ++invisible;
      EXPECT_EQ(by_name_and_time.count({"ProbeToTracker", p.t_us}), 0u)
          << "a transform out of view";
      continue;
    }
    ++visible;
    auto tool = by_name_and_time.find({"ProbeToTracker", p.t_us});
    auto tip = by_name_and_time.find({"ProbeTipToTracker", p.t_us});
    if (tool == by_name_and_time.end() || tip == by_name_and_time.end()) continue;
    ++matched;
    // float32 on the wire: the pose to 1e-6 relative.
    const Eigen::Matrix4d want = server::igtl::TrackerFromTool(p, s.rig.tool.tip_in_tool).matrix();
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c)
        ASSERT_NEAR(tool->second.matrix(r, c), want(r, c),
                    1e-6 * std::max(1.0, std::abs(want(r, c))))
            << "t_us " << p.t_us << " element (" << r << "," << c << ") seed " << seed;
    const Eigen::Vector3d tip_origin = tip->second.matrix.topRightCorner<3, 1>();
    EXPECT_LT((tip_origin - p.tip).norm(), 1e-6 * p.tip.norm()) << "t_us " << p.t_us;
    const Eigen::Vector3d tip_by_tool =
        (tool->second.matrix * s.rig.tool.tip_in_tool.homogeneous()).hnormalized();
    EXPECT_LT((tip_by_tool - p.tip).norm(), 1e-3);
  }
  // Figures for the report (--gtest_output=json lists them).
  RecordProperty("live_poses", static_cast<int>(poses.size()));
  RecordProperty("visible", visible);
  RecordProperty("matched", matched);
  RecordProperty("stalled_client_drops", static_cast<int>(s.igtl->stats().poses_dropped));
  RecordProperty("worst_live_latency_us", static_cast<int>(worst_latency_us));
  EXPECT_GE(visible, (kFrames - (kHideTo - kHideFrom)) * 9 / 10) << "seed " << seed;
  // The reading client keeps up: every visible pose, bar a few an overloaded
  // host lets its 8-message queue drop.
  EXPECT_GE(matched, visible * 9 / 10) << "seed " << seed;
  EXPECT_GT(invisible, 0);
  // The probe left view: OUT_OF_VIEW for both names, then OK when it came back.
  std::vector<std::string> statuses;
  for (const auto& m : received) {
    if (m.type == "STATUS" && m.device == "ProbeToTracker") statuses.push_back(m.error_name);
  }
  ASSERT_GE(statuses.size(), 3u);
  EXPECT_EQ(statuses[0], "OK");
  EXPECT_NE(std::find(statuses.begin(), statuses.end(), "OUT_OF_VIEW"), statuses.end());
  EXPECT_EQ(statuses.back(), "OK");
  // The stalled client filled its queue; /ws/live was not held up by it.
  EXPECT_GT(s.igtl->stats().poses_dropped, 0) << "the stalled client never filled its queue";
  EXPECT_LT(worst_latency_us, 50'000);
}

}  // namespace
}  // namespace station
