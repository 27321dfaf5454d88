// The OpenIGTLink server against a client built on the library's own socket
// and message classes, on 127.0.0.1 with an ephemeral port.
#include "server/igtl/igtl_server.h"

#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <random>
#include <thread>

#include "server/igtl/igtl_messages.h"
#include "server/igtl/testing/igtl_test_client.h"

namespace station::server::igtl {
namespace {

using testing::IgtlTestClient;
using testing::Received;

constexpr int64_t kT0 = 1'765'000'000'000'000;
const Eigen::Vector3d kTipInTool(1.5, -2.0, 95.0);

std::unique_ptr<IgtlServer> StartServer(double max_hz = 0, size_t capacity = 32) {
  IgtlServerOptions o;
  o.port = 0;
  o.max_hz = max_hz;
  o.queue_capacity = capacity;
  auto server = IgtlServer::Start(o);
  EXPECT_TRUE(server.ok()) << server.error().message;
  return server.ok() ? std::move(server).value() : nullptr;
}

// Waits until the server has `n` clients (accepting is asynchronous).
void WaitForClients(const IgtlServer& server, int64_t n) {
  for (int i = 0; i < 200 && server.stats().clients_connected != n; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  ASSERT_EQ(server.stats().clients_connected, n);
}

core::PoseMessage Visible(int64_t t_us, std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-150, 150);
  core::PoseMessage pose;
  pose.t_us = t_us;
  pose.visible = true;
  pose.rotation = Eigen::Quaterniond::UnitRandom();
  pose.tip = {u(rng), u(rng), u(rng) + 1000};
  return pose;
}

core::PoseMessage Invisible(int64_t t_us, std::string reason) {
  core::PoseMessage pose;
  pose.t_us = t_us;
  pose.reason = std::move(reason);
  return pose;
}

// The next message that is not STATUS.
std::optional<Received> NextTransform(IgtlTestClient& client, int timeout_ms = 2000) {
  while (auto m = client.Next(timeout_ms)) {
    if (m->type != "STATUS") return m;
  }
  return std::nullopt;
}

// float32 on the wire: relative 1e-6 is well above its rounding.
void ExpectMatrixNear(const Eigen::Matrix4d& got, const Eigen::Matrix4d& want) {
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c)
      EXPECT_NEAR(got(r, c), want(r, c), 1e-6 * std::max(1.0, std::abs(want(r, c))))
          << "element (" << r << "," << c << ")";
}

TEST(IgtlServer, StreamsToolAndTipTransformsWithCaptureTimes) {
  // A queue for the whole burst: none of it is dropped.
  auto server = StartServer(/*max_hz=*/0, /*capacity=*/256);
  ASSERT_TRUE(server);
  auto client = IgtlTestClient::Connect(server->port());
  ASSERT_TRUE(client);
  WaitForClients(*server, 1);
  std::mt19937 rng(11);
  std::vector<core::PoseMessage> sent;
  for (int i = 0; i < 40; ++i) {
    sent.push_back(Visible(kT0 + i * 10'000, rng));
    server->OnPose(sent.back(), kTipInTool);
  }
  // The tool came into view: STATUS OK for both names first.
  for (const char* name : {"ProbeToTracker", "ProbeTipToTracker"}) {
    auto status = client->Next(2000);
    ASSERT_TRUE(status);
    EXPECT_EQ(status->type, "STATUS");
    EXPECT_EQ(status->device, name);
    EXPECT_EQ(status->code, 1);
  }
  for (const auto& pose : sent) {
    auto tool = client->Next(2000), tip = client->Next(2000);
    ASSERT_TRUE(tool && tip);
    EXPECT_EQ(tool->device, "ProbeToTracker");
    EXPECT_EQ(tip->device, "ProbeTipToTracker");
    EXPECT_EQ(tool->t_us, pose.t_us);
    EXPECT_EQ(tip->t_us, pose.t_us);
    ExpectMatrixNear(tool->matrix, TrackerFromTool(pose, kTipInTool).matrix());
    // The tool frame carries the tip offset onto the tip; the tip frame's
    // origin is the tip.
    const Eigen::Vector3d tip_from_tool = (tool->matrix * kTipInTool.homogeneous()).hnormalized();
    EXPECT_LT((tip_from_tool - pose.tip).norm(), 1e-3);
    EXPECT_LT((tip->matrix.topRightCorner<3, 1>() - pose.tip).norm(), 1e-3);
  }
}

TEST(IgtlServer, SendsNotTrackedStatusWhenTheToolLeavesView) {
  auto server = StartServer();
  ASSERT_TRUE(server);
  auto client = IgtlTestClient::Connect(server->port());
  ASSERT_TRUE(client);
  WaitForClients(*server, 1);
  std::mt19937 rng(3);
  server->OnPose(Visible(kT0, rng), kTipInTool);
  server->OnPose(Invisible(kT0 + 10'000, "too few markers"), kTipInTool);
  server->OnPose(Invisible(kT0 + 20'000, "too few markers"), kTipInTool);
  const auto back = Visible(kT0 + 30'000, rng);
  server->OnPose(back, kTipInTool);
  std::vector<Received> got;
  while (auto m = client->Next(500)) got.push_back(*m);
  // OK x2, the pose x2, OUT_OF_VIEW x2 (once, not per invisible pose), OK x2,
  // the pose x2.
  ASSERT_EQ(got.size(), 10u);
  EXPECT_EQ(got[4].type, "STATUS");
  EXPECT_EQ(got[4].device, "ProbeToTracker");
  EXPECT_EQ(got[4].code, ::igtl::StatusMessage::STATUS_NOT_PRESENT);
  EXPECT_EQ(got[4].error_name, "OUT_OF_VIEW");
  EXPECT_EQ(got[4].status_text, "too few markers");
  EXPECT_EQ(got[4].t_us, kT0 + 10'000);
  EXPECT_EQ(got[5].device, "ProbeTipToTracker");
  EXPECT_EQ(got[5].code, ::igtl::StatusMessage::STATUS_NOT_PRESENT);
  EXPECT_EQ(got[6].type, "STATUS");
  EXPECT_EQ(got[6].code, ::igtl::StatusMessage::STATUS_OK);
  EXPECT_EQ(got[8].type, "TRANSFORM");
  EXPECT_EQ(got[8].t_us, back.t_us);
}

TEST(IgtlServer, SendsTheRegistrationOnConnectAndWhenItChanges) {
  auto server = StartServer();
  ASSERT_TRUE(server);
  core::RigidTransform ct_from_world{
      Eigen::AngleAxisd(0.4, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix(),
      Eigen::Vector3d(-12.5, 40.0, 310.0)};
  server->SetRegistration(ct_from_world);
  auto client = IgtlTestClient::Connect(server->port());
  ASSERT_TRUE(client);
  Eigen::Matrix4d want = Eigen::Matrix4d::Identity();
  want.topLeftCorner<3, 3>() = ct_from_world.rotation;
  want.topRightCorner<3, 1>() = ct_from_world.translation;
  auto ct = client->Next(2000), ras = client->Next(2000);
  ASSERT_TRUE(ct && ras);
  EXPECT_EQ(ct->device, "TrackerToCT");
  ExpectMatrixNear(ct->matrix, want);
  EXPECT_EQ(ras->device, "TrackerToRAS");
  ExpectMatrixNear(ras->matrix, RasFromLps() * want);
  // A new solve goes to the connected client.
  ct_from_world.translation.x() += 5.0;
  want(0, 3) += 5.0;
  server->SetRegistration(ct_from_world);
  auto again = client->Next(2000);
  ASSERT_TRUE(again);
  EXPECT_EQ(again->device, "TrackerToCT");
  ExpectMatrixNear(again->matrix, want);
}

TEST(IgtlServer, CapsTheRatePerClientByCaptureTime) {
  auto server = StartServer(/*max_hz=*/20, /*capacity=*/256);
  ASSERT_TRUE(server);
  auto client = IgtlTestClient::Connect(server->port());
  ASSERT_TRUE(client);
  WaitForClients(*server, 1);
  std::mt19937 rng(5);
  // One second of poses at 100 Hz with a little capture jitter.
  std::uniform_int_distribution<int> jitter(-1500, 1500);
  for (int i = 0; i < 100; ++i) server->OnPose(Visible(kT0 + i * 10'000 + jitter(rng), rng), {});
  int transforms = 0;
  int64_t last_t = 0;
  while (auto m = NextTransform(*client, 500)) {
    if (m->device != "ProbeToTracker") continue;
    if (transforms > 0) {
      // Slots 50 ms apart, a pose up to a quarter period early takes one.
      EXPECT_GE(m->t_us - last_t, 35'000);
    }
    last_t = m->t_us;
    ++transforms;
  }
  EXPECT_GE(transforms, 19);
  EXPECT_LE(transforms, 21);
}

TEST(IgtlServer, AnswersGetStatusAndIgnoresOtherMessages) {
  auto server = StartServer();
  ASSERT_TRUE(server);
  auto client = IgtlTestClient::Connect(server->port());
  ASSERT_TRUE(client);
  WaitForClients(*server, 1);
  server->OnPose(Invisible(kT0, "no markers"), {});
  // Slicer may send its own transforms and strings: read and ignored.
  auto transform = ::igtl::TransformMessage::New();
  transform->SetDeviceName("NeedleToRAS");
  ASSERT_TRUE(client->Send(*transform));
  auto get = ::igtl::GetStatusMessage::New();
  get->SetDeviceName("ProbeToTracker");
  ASSERT_TRUE(client->Send(*get));
  std::vector<Received> got;
  while (auto m = client->Next(500)) got.push_back(*m);
  // The out-of-view status (x2), then the answer.
  ASSERT_EQ(got.size(), 3u);
  EXPECT_EQ(got[2].type, "STATUS");
  EXPECT_EQ(got[2].device, "ProbeToTracker");
  EXPECT_EQ(got[2].code, ::igtl::StatusMessage::STATUS_NOT_PRESENT);
  EXPECT_EQ(got[2].status_text, "no markers");
  auto station = ::igtl::GetStatusMessage::New();
  ASSERT_TRUE(client->Send(*station));
  auto answer = client->Next(2000);
  ASSERT_TRUE(answer);
  EXPECT_EQ(answer->device, "Station");
  EXPECT_EQ(answer->code, ::igtl::StatusMessage::STATUS_OK);
  EXPECT_EQ(server->stats().status_requests, 2);
  EXPECT_EQ(server->stats().messages_ignored, 1);
  EXPECT_EQ(server->stats().clients_connected, 1);
}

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

TEST(IgtlServer, AStalledClientDropsItsOwnPosesOnly) {
  auto server = StartServer(/*max_hz=*/0, /*capacity=*/8);
  ASSERT_TRUE(server);
  const int stalled = StalledClient(server->port());
  auto reader = IgtlTestClient::Connect(server->port());
  ASSERT_TRUE(reader);
  WaitForClients(*server, 2);
  std::mt19937 rng(9);
  const int kPoses = 2000;  // ~400 kB per client, far beyond the socket buffers
  int received = 0;
  bool got_last = false;
  std::thread read_all([&] {
    while (auto m = reader->Next(2000)) {
      if (m->type == "TRANSFORM" && m->device == "ProbeToTracker") ++received;
      got_last = m->t_us == kT0 + (kPoses - 1) * 1000;
      if (got_last) break;
    }
  });
  for (int i = 0; i < kPoses; ++i) {
    server->OnPose(Visible(kT0 + i * 1000, rng), kTipInTool);
    if (i % 100 == 0) std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  read_all.join();
  // The reading client got the newest pose (a full queue drops the oldest);
  // the stalled one lost poses, and the server did not block on it.
  EXPECT_TRUE(got_last);
  EXPECT_GT(received, 0);
  EXPECT_GT(server->stats().poses_dropped, 0);
  ::close(stalled);
}

TEST(IgtlServerOptions, RejectsBadValues) {
  IgtlServerOptions o;
  EXPECT_TRUE(o.Validate().ok());
  o.max_hz = -1;
  EXPECT_FALSE(o.Validate().ok());
  o = {};
  o.max_hz = std::nan("");
  EXPECT_FALSE(o.Validate().ok());
  o = {};
  o.queue_capacity = 1;
  EXPECT_FALSE(o.Validate().ok());
}

TEST(IgtlServer, ABusyPortIsAnErrorNamingIt) {
  auto first = StartServer();
  ASSERT_TRUE(first);
  IgtlServerOptions o;
  o.port = first->port();
  auto second = IgtlServer::Start(o);
  ASSERT_FALSE(second.ok());
  EXPECT_NE(second.error().message.find(std::to_string(first->port())), std::string::npos);
}

}  // namespace
}  // namespace station::server::igtl
