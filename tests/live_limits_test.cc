// Loopback tests of what browsers may do to a running station (issue 15):
// /ws/live takes known view ids only, at a bounded rate per connection;
// session events are redacted for clients without the instructor token;
// camera previews need it; C-arm renders queue on their own thread and
// answer 429 when full, so that the worker pool keeps serving.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <functional>
#include <future>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <thread>
#include <vector>

#include "core/io/clock.h"
#include "core/protocol.h"
#include "server/station_server.h"
#include "tests/support/synthetic_rig.h"
#include "tests/support/ws_client.h"

namespace station {
namespace {

using namespace std::chrono_literals;
using server::StationServer;
using testing::WsClient;
using testing::WsConnectOptions;

constexpr char kAgentToken[] = "live-limits-agent-token";
// Instructor tokens are 64 characters (Accounts); this check takes one.
const std::string kInstructorToken(64, 'a');

// Two preset views; renders wait until the test releases them.
class HeldViews : public server::ViewProvider {
 public:
  std::vector<server::ViewInfo> Views() const override {
    return {{"ap", "AP", 0, 0, 4, 4, {}}, {"lat", "LAT", 90, 0, 4, 4, {}}};
  }
  core::Result<std::string> ViewImageJpeg(const std::string&) const override { return Jpeg(); }
  core::Result<std::string> RenderJpeg(double, double) const override {
    std::unique_lock lock(mutex_);
    ++entered_;
    changed_.notify_all();
    changed_.wait_for(lock, 10s, [this] { return released_; });
    return Jpeg();
  }
  void Release() {
    std::lock_guard lock(mutex_);
    released_ = true;
    changed_.notify_all();
  }
  bool WaitEntered(int n) const {
    std::unique_lock lock(mutex_);
    return changed_.wait_for(lock, 5s, [&] { return entered_ >= n; });
  }
  int entered() const {
    std::lock_guard lock(mutex_);
    return entered_;
  }

 private:
  static std::string Jpeg() { return std::string("\xFF\xD8\xFF\xE0", 4); }
  mutable std::mutex mutex_;
  mutable std::condition_variable changed_;
  mutable int entered_ = 0;
  bool released_ = false;
};

struct Station {
  // `token_valid`: whether kInstructorToken is valid now (a test flips it:
  // expiry or logout).
  explicit Station(
      std::shared_ptr<std::atomic<bool>> token_valid = std::make_shared<std::atomic<bool>>(true)) {
    rig = testing::MakeRig(testing::ServerRigOptions(2));
    server::StationServerOptions options;
    options.port = 0;
    options.agent_token = kAgentToken;
    server = std::make_unique<StationServer>(testing::RigCalibration(rig), rig.tool, options);
    server->SetLiveMessageHandler([this](const core::BrowserMessage&) { ++forwarded; });
    server->SetInstructorCheck([token_valid](const std::string& token) {
      return token == kInstructorToken && token_valid->load();
    });
    server->SetViewProvider(views);
    EXPECT_TRUE(server->Start().ok());
  }
  ~Station() {
    views->Release();
    server->Stop();
  }
  uint16_t port() const { return server->port(); }
  std::unique_ptr<WsClient> Live() {
    auto live = WsClient::Connect(port(), WsConnectOptions{});
    EXPECT_TRUE(live);
    return live;
  }
  int forwarded_now() const { return forwarded.load(); }

  testing::Rig rig;
  std::shared_ptr<HeldViews> views = std::make_shared<HeldViews>();
  std::unique_ptr<StationServer> server;
  std::atomic<int> forwarded{0};
};

// The next message of `type` within `timeout` (others skipped).
std::optional<nlohmann::json> NextOfType(WsClient& client, const std::string& type,
                                         std::chrono::milliseconds timeout = 2s) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < deadline) {
    auto text = client.Next(50ms);
    if (!text) continue;
    auto j = nlohmann::json::parse(*text, nullptr, false);
    if (j.is_object() && j.value("type", "") == type) return j;
  }
  return std::nullopt;
}

bool WaitFor(const std::function<bool()>& done) {
  for (int i = 0; i < 200 && !done(); ++i) std::this_thread::sleep_for(10ms);
  return done();
}

TEST(LiveLimits, ForwardsKnownViewsOnly) {
  Station s;
  auto live = s.Live();
  live->Send(R"({"type":"view","id":"ap"})");
  live->Send(R"({"type":"shot","view":"lat"})");
  ASSERT_TRUE(WaitFor([&] { return s.forwarded_now() == 2; }));
  live->Send(R"({"type":"view","id":"made-up-view"})");
  auto error = NextOfType(*live, "error");
  ASSERT_TRUE(error);
  EXPECT_NE(error->dump().find("unknown view 'made-up-view'"), std::string::npos) << *error;
  live->Send(R"({"type":"shot","view":"another"})");
  ASSERT_TRUE(NextOfType(*live, "error"));
  EXPECT_EQ(s.forwarded_now(), 2);
  EXPECT_EQ(s.server->metrics().live_unknown_views.load(), 2);
}

TEST(LiveLimits, RateLimitsEachConnection) {
  Station s;
  auto flood = s.Live();
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < 300; ++i) flood->Send(R"({"type":"view","id":"ap"})");
  ASSERT_TRUE(NextOfType(*flood, "error"));  // "too many messages"
  std::this_thread::sleep_for(200ms);        // what was sent has been read
  const double elapsed_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  // The burst (40) plus 20/s for the time it took.
  EXPECT_GE(s.forwarded_now(), 40);
  EXPECT_LE(s.forwarded_now(), 40 + static_cast<int>(20 * elapsed_s) + 2);
  EXPECT_GT(s.server->metrics().live_rate_limited.load(), 200);
  // Another connection has its own allowance.
  const int before = s.forwarded_now();
  auto other = s.Live();
  other->Send(R"({"type":"view","id":"lat"})");
  EXPECT_TRUE(WaitFor([&] { return s.forwarded_now() == before + 1; }));
}

TEST(LiveLimits, RedactsSessionEventsForClientsWithoutTheInstructorToken) {
  Station s;
  auto anonymous = s.Live();
  auto instructor = s.Live();
  auto wrong = s.Live();
  instructor->Send(R"({"type":"auth","token":")" + kInstructorToken + R"("})");
  auto ok = NextOfType(*instructor, "auth");
  ASSERT_TRUE(ok);
  EXPECT_EQ((*ok)["ok"], true);
  wrong->Send(R"({"type":"auth","token":"not-a-token"})");
  auto refused = NextOfType(*wrong, "error");
  ASSERT_TRUE(refused);
  EXPECT_NE(refused->dump().find("unknown or expired token"), std::string::npos);

  const core::SessionEventMessage event{"started",
                                        {{"id", 7},
                                         {"state", "recording"},
                                         {"mode", "live"},
                                         {"trainee", "Zoë"},
                                         {"task", "menisc"},
                                         {"instructor", "ann"},
                                         {"metrics", {{"shots", 3}}}}};
  s.server->BroadcastEvent(core::Encode(event), core::EncodeRedacted(event));
  auto full = NextOfType(*instructor, "session");
  ASSERT_TRUE(full);
  EXPECT_EQ((*full)["trainee"], "Zoë");
  for (auto* client : {anonymous.get(), wrong.get()}) {
    auto redacted = NextOfType(*client, "session");
    ASSERT_TRUE(redacted);
    EXPECT_EQ(*redacted, (nlohmann::json{{"type", "session"},
                                         {"event", "started"},
                                         {"id", 7},
                                         {"state", "recording"},
                                         {"mode", "live"}}));
  }
}

// Issue 15: a live connection kept its instructor rights after its token
// expired or was logged out.
TEST(LiveLimits, ExpiredOrRevokedTokenLosesInstructorRights) {
  auto token_valid = std::make_shared<std::atomic<bool>>(true);
  Station s(token_valid);
  auto instructor = s.Live();
  instructor->Send(R"({"type":"auth","token":")" + kInstructorToken + R"("})");
  auto ok = NextOfType(*instructor, "auth");
  ASSERT_TRUE(ok);
  const core::SessionEventMessage event{
      "started", {{"id", 7}, {"state", "recording"}, {"mode", "live"}, {"trainee", "Zoë"}}};
  // Rechecks (one a second) pass: the rights stay.
  std::this_thread::sleep_for(2500ms);
  s.server->BroadcastEvent(core::Encode(event), core::EncodeRedacted(event));
  auto full = NextOfType(*instructor, "session");
  ASSERT_TRUE(full);
  EXPECT_EQ((*full)["trainee"], "Zoë");

  token_valid->store(false);  // the token expires, or POST /api/logout revoked it
  auto withdrawn = NextOfType(*instructor, "error", 3s);
  ASSERT_TRUE(withdrawn) << "no message when the token stopped being valid";
  EXPECT_NE(withdrawn->dump().find("expired or was revoked"), std::string::npos) << *withdrawn;
  s.server->BroadcastEvent(core::Encode(event), core::EncodeRedacted(event));
  auto redacted = NextOfType(*instructor, "session");
  ASSERT_TRUE(redacted);
  EXPECT_FALSE(redacted->contains("trainee")) << *redacted;

  // A new valid token restores them.
  token_valid->store(true);
  instructor->Send(R"({"type":"auth","token":")" + kInstructorToken + R"("})");
  ASSERT_TRUE(NextOfType(*instructor, "auth"));
  s.server->BroadcastEvent(core::Encode(event), core::EncodeRedacted(event));
  auto again = NextOfType(*instructor, "session");
  ASSERT_TRUE(again);
  EXPECT_EQ((*again)["trainee"], "Zoë");
}

TEST(LiveLimits, PreviewsNeedTheInstructorTokenOrASignedUrl) {
  Station s;
  WsConnectOptions o;
  o.target = "/ws/agent";
  o.bearer_token = kAgentToken;
  auto agent = WsClient::Connect(s.port(), o);
  ASSERT_TRUE(agent);
  const auto& c = s.rig.cameras[0];
  agent->Send(core::Encode(core::HelloMessage{c.name(), c.width(), c.height(), 30, "test"}));
  agent->Send(R"({"type":"preview","camera":")" + c.name() +
              R"(","seq":1,"width":4,"height":3,"jpeg_base64":"/9j/4AAQSkZJRgAB"})");
  const std::string path = "/api/cameras/" + c.name() + "/preview.jpg";
  const std::map<std::string, std::string> bearer{{"Authorization", "Bearer " + kInstructorToken}};
  ASSERT_TRUE(
      WaitFor([&] { return testing::HttpRequest(s.port(), "GET", path, bearer).status == 200; }));
  EXPECT_EQ(testing::HttpRequest(s.port(), "GET", path).status, 401);
  EXPECT_EQ(testing::HttpRequest(s.port(), "GET", path + "?token=" + std::string(64, 'b')).status,
            401);
  // Without the token /api/cameras names the bare path; with it a signed one.
  auto anonymous =
      nlohmann::json::parse(testing::HttpRequest(s.port(), "GET", "/api/cameras").body);
  EXPECT_EQ(anonymous[0]["preview_url"], path);
  auto listed =
      nlohmann::json::parse(testing::HttpRequest(s.port(), "GET", "/api/cameras", bearer).body);
  const std::string signed_url = listed[0]["preview_url"];
  ASSERT_EQ(signed_url.rfind(path + "?exp=", 0), 0u) << signed_url;
  const auto image = testing::HttpRequest(s.port(), "GET", signed_url);  // as an <img> loads it
  EXPECT_EQ(image.status, 200);
  EXPECT_EQ(image.content_type, "image/jpeg");
  // "/9j/4AAQSkZJRgAB" is the base64 of a JPEG/JFIF file's first 12 bytes.
  EXPECT_EQ(image.body, std::string("\xFF\xD8\xFF\xE0\x00\x10JFIF\x00\x01", 12));
  std::string tampered = signed_url;
  tampered.back() = tampered.back() == '0' ? '1' : '0';
  EXPECT_EQ(testing::HttpRequest(s.port(), "GET", tampered).status, 401);
  const std::string other = "/api/cameras/" + s.rig.cameras[1].name() + "/preview.jpg";
  EXPECT_EQ(testing::HttpRequest(s.port(), "GET", other + signed_url.substr(path.size())).status,
            401);  // signed for another camera
}

// One render runs, four wait, the rest get 429 at once; meanwhile the worker
// pool (two threads) still answers its blocking routes.
TEST(LiveLimits, RendersQueueApartAndAnswer429WhenFull) {
  Station s;
  std::vector<std::future<int>> renders;
  auto render = [&](int i) {
    return std::async(std::launch::async, [&s, i] {
      return testing::HttpRequest(
                 s.port(), "GET",
                 "/api/views/render.jpg?orbital=" + std::to_string(i) + "&angular=0")
          .status;
    });
  };
  renders.push_back(render(0));
  ASSERT_TRUE(s.views->WaitEntered(1));
  for (int i = 1; i <= 4; ++i) renders.push_back(render(i));
  std::this_thread::sleep_for(300ms);  // the four are queued behind the first
  EXPECT_EQ(testing::HttpRequest(s.port(), "GET", "/api/views/render.jpg?orbital=9").status, 429);
  // Blocking routes of the pool are not held up by the renders.
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_EQ(testing::HttpRequest(s.port(), "GET", "/api/cameras").status, 200);
  EXPECT_EQ(testing::HttpRequest(s.port(), "GET", "/api/cameras").status, 200);
  EXPECT_EQ(testing::HttpRequest(s.port(), "GET", "/api/cameras").status, 200);
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 2s);
  EXPECT_EQ(s.views->entered(), 1);  // one render at a time
  s.views->Release();
  for (auto& r : renders) EXPECT_EQ(r.get(), 200);
  EXPECT_EQ(s.views->entered(), 5);
}

}  // namespace
}  // namespace station
