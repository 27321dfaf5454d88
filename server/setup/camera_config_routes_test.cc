// The camera config routes through the router: instructor auth, 404 for an
// unknown camera, 400/422 naming what is wrong before anything is pushed,
// 503 without an agent, and the agent's acceptance or rejection.
#include "server/setup/camera_config_routes.h"

#include <gtest/gtest.h>

#include "server/sessions/test_util.h"
#include "server/setup/route_test_support.h"

namespace station::server::setup {
namespace {

using nlohmann::json;
using server::net::HttpRequest;
using server::net::HttpResponse;

const json kReported = json::parse(
    R"({"markers":[{"id":1,"name":"green","h":[45,80],"s":[90,255],"v":[50,255]},
                   {"id":4,"name":"red","h":[170,8],"s":[90,255],"v":[50,255]}],"max_per_id":1})");

class CameraConfigRoutesTest : public ::testing::Test {
 protected:
  CameraConfigRoutesTest() {
    CameraConfigHooks hooks;
    hooks.reported =
        [this](const std::string& camera) -> core::Result<std::optional<net::ReportedConfig>> {
      if (camera != "left" && camera != "right")
        return core::NotFound("unknown camera '" + camera + "'");
      if (camera == "right" || !connected_) return std::optional<net::ReportedConfig>();
      return std::optional<net::ReportedConfig>(net::ReportedConfig{kReported, true, 1'000'000});
    };
    hooks.connected = [this](const std::string& camera) { return camera == "left" && connected_; };
    hooks.push = [this](const std::string&, json body) -> core::Result<net::ReportedConfig> {
      pushed_.push_back(body);
      if (!agent_error_.empty()) return core::Fail(agent_error_);
      if (!connected_) return core::Unavailable("no agent is connected for camera 'left'");
      json config = kReported;
      config["markers"][1]["h"] = body["markers"][0]["h"];
      return net::ReportedConfig{config, true, 2'000'000};
    };
    hooks.steady_now_us = [] { return int64_t{2'500'000}; };
    AddCameraConfigRoutes(routes_.router(), routes_.accounts(), std::move(hooks));
  }

  HttpResponse Call(const std::string& method, const std::string& target,
                    const std::string& body = "", std::optional<std::string> token = {}) {
    return routes_.Call(method, target, body, std::move(token));
  }
  static std::string Error(const HttpResponse& r) { return testing::InstructorRoutes::Error(r); }

  sessions::testing::TempDir dir_;
  testing::InstructorRoutes routes_{dir_ / "station.db"};
  bool connected_ = true;
  std::string agent_error_;
  std::vector<json> pushed_;
};

TEST_F(CameraConfigRoutesTest, GetShowsWhatTheAgentReported) {
  auto r = Call("GET", "/api/cameras/left/config");
  ASSERT_EQ(r.status, 200) << r.body;
  const json j = json::parse(r.body);
  EXPECT_EQ(j["camera"], "left");
  EXPECT_TRUE(j["connected"].get<bool>());
  EXPECT_TRUE(j["persisted"].get<bool>());
  EXPECT_EQ(j["config"], kReported);
  EXPECT_EQ(j["age_ms"], 1500);
  EXPECT_EQ(Call("GET", "/api/cameras/left/config", "", "").status, 401);
  EXPECT_EQ(Call("GET", "/api/cameras/nope/config").status, 404);
  auto none = Call("GET", "/api/cameras/right/config");
  EXPECT_EQ(none.status, 503);
  EXPECT_NE(Error(none).find("no agent is connected for camera 'right'"), std::string::npos);
}

TEST_F(CameraConfigRoutesTest, PutPushesAndAnswersWithTheAgentsConfig) {
  auto r = Call("PUT", "/api/cameras/left/config",
                R"({"type":"x","request":"mine","markers":[{"id":4,"h":[172,6]}]})");
  ASSERT_EQ(r.status, 200) << r.body;
  const json j = json::parse(r.body);
  EXPECT_TRUE(j["accepted"].get<bool>());
  EXPECT_EQ(j["config"]["markers"][1]["h"], json::parse("[172,6]"));
  ASSERT_EQ(pushed_.size(), 1u);
  // The server names the request and the type itself.
  EXPECT_FALSE(pushed_[0].contains("type"));
  EXPECT_FALSE(pushed_[0].contains("request"));
  EXPECT_EQ(Call("PUT", "/api/cameras/left/config", R"({"max_per_id":2})", "").status, 401);
}

TEST_F(CameraConfigRoutesTest, BadBodiesAreRefusedBeforeAnythingIsPushed) {
  auto not_json = Call("PUT", "/api/cameras/left/config", "{markers");
  EXPECT_EQ(not_json.status, 400);
  EXPECT_NE(Error(not_json).find("not valid JSON"), std::string::npos) << not_json.body;
  EXPECT_EQ(Call("PUT", "/api/cameras/left/config", "[1,2]").status, 400);
  const std::pair<const char*, const char*> cases[] = {
      {R"({"markers":[{"id":4,"h":[172,190]}]})", "config: markers[0].h: values must be 0..179"},
      {R"({"markers":[{"id":1,"s":[200,100]}]})", "markers[0].s"},
      {R"({"markers":[{"name":"red"}]})", "markers[0].id"},
      {R"({"max_per_id":"two"})", "max_per_id"},
  };
  for (const auto& [body, what] : cases) {
    auto r = Call("PUT", "/api/cameras/left/config", body);
    EXPECT_EQ(r.status, 422) << body;
    EXPECT_NE(Error(r).find(what), std::string::npos) << body << " -> " << r.body;
  }
  EXPECT_EQ(Call("PUT", "/api/cameras/nope/config", R"({"max_per_id":2})").status, 404);
  EXPECT_TRUE(pushed_.empty());
}

TEST_F(CameraConfigRoutesTest, NoAgentIs503AndARejectionIs422WithTheAgentsText) {
  connected_ = false;
  auto offline = Call("PUT", "/api/cameras/left/config", R"({"markers":[{"id":4,"h":[172,6]}]})");
  EXPECT_EQ(offline.status, 503);
  EXPECT_NE(Error(offline).find("no agent is connected"), std::string::npos) << offline.body;
  connected_ = true;
  agent_error_ = "pushed config: cannot save the config to /var/lib/pi-agent/markers.json";
  auto rejected = Call("PUT", "/api/cameras/left/config", R"({"markers":[{"id":4,"h":[172,6]}]})");
  EXPECT_EQ(rejected.status, 422);
  const json j = json::parse(rejected.body);
  EXPECT_EQ(j["agent_error"], agent_error_);
  EXPECT_NE(j["error"].get<std::string>().find("camera 'left' rejected the config"),
            std::string::npos);
}

}  // namespace
}  // namespace station::server::setup
