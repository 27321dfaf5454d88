// The capture routes through the server's router: instructor auth, the
// statuses of SETUP_API.md (201, 409, 422, 404, 413, 401) and the agent's
// still upload with its own token.
#include "server/setup/capture_routes.h"

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

#include "server/sessions/test_util.h"
#include "server/setup/route_test_support.h"
#include "tests/support/synthetic_rig.h"

namespace station::server::setup {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using server::net::HttpRequest;
using server::net::HttpResponse;

class CaptureRoutesTest : public ::testing::Test {
 protected:
  CaptureRoutesTest() {
    CaptureServiceOptions options;
    options.data_dir = dir_.path();
    options.agent_token = "agent-secret";
    options.max_still_bytes = 64 * 1024;
    CaptureHooks hooks;
    hooks.image_size = [](const std::string& camera) -> std::optional<std::pair<int, int>> {
      if (camera == "left") return std::pair{64, 48};
      return std::nullopt;
    };
    hooks.send_to_agent = [this](const std::string& camera, std::string text) -> core::Status {
      if (camera != "left") return core::NotFound("no agent for camera '" + camera + "'");
      sent_.push_back(std::move(text));
      return core::OkStatus();
    };
    captures_ = std::make_unique<CaptureService>(options, hooks);
    STATION_CHECK(captures_->Open().ok(), "open");
    AddCaptureRoutes(routes_.router(), routes_.accounts(), *captures_);
  }

  HttpResponse Call(const std::string& method, const std::string& target,
                    const std::string& body = "", std::optional<std::string> token = {},
                    const std::string& content_type = "application/json") {
    return routes_.Call(method, target, body, std::move(token), content_type);
  }
  static std::string Error(const HttpResponse& r) { return testing::InstructorRoutes::Error(r); }
  std::string StartBoard() {
    auto r = Call("POST", "/api/captures", R"({"kind":"board"})");
    STATION_CHECK(r.status == 201, r.body);
    return json::parse(r.body)["id"];
  }

  sessions::testing::TempDir dir_;
  testing::InstructorRoutes routes_{dir_ / "station.db"};
  std::unique_ptr<CaptureService> captures_;
  std::vector<std::string> sent_;
};

TEST_F(CaptureRoutesTest, InstructorRoutesNeedALogin) {
  EXPECT_EQ(Call("GET", "/api/captures", "", "").status, 401);
  EXPECT_EQ(Call("POST", "/api/captures", R"({"kind":"wand"})", "wrong").status, 401);
  // The agent token is no instructor's.
  EXPECT_EQ(Call("GET", "/api/captures", "", "agent-secret").status, 401);
}

TEST_F(CaptureRoutesTest, StartListGetStop) {
  auto created = Call("POST", "/api/captures", R"({"kind":"wand","max_duration_s":30})");
  ASSERT_EQ(created.status, 201) << created.body;
  const json c = json::parse(created.body);
  const std::string id = c["id"];
  EXPECT_EQ(c["state"], "recording");
  EXPECT_TRUE(c["stop_reason"].is_null());
  EXPECT_EQ(c["max_duration_s"], 30.0);

  auto busy = Call("POST", "/api/captures", R"({"kind":"frame"})");
  EXPECT_EQ(busy.status, 409);
  EXPECT_NE(Error(busy).find(id), std::string::npos);

  auto list = Call("GET", "/api/captures");
  ASSERT_EQ(list.status, 200);
  EXPECT_EQ(json::parse(list.body)["captures"][0]["id"], id);
  EXPECT_EQ(Call("GET", "/api/captures/" + id).status, 200);
  EXPECT_EQ(Call("GET", "/api/captures/nope").status, 404);

  for (int i = 0; i < 2; ++i) {  // idempotent
    auto stopped = Call("POST", "/api/captures/" + id + "/stop");
    ASSERT_EQ(stopped.status, 200) << stopped.body;
    EXPECT_EQ(json::parse(stopped.body)["state"], "stopped");
    EXPECT_EQ(json::parse(stopped.body)["stop_reason"], "requested");
  }
  EXPECT_EQ(Call("POST", "/api/captures/nope/stop").status, 404);
}

TEST_F(CaptureRoutesTest, BadRequestsAreRefusedClearly) {
  auto kind = Call("POST", "/api/captures", R"({"kind":"magic"})");
  EXPECT_EQ(kind.status, 422);
  EXPECT_NE(Error(kind).find("magic"), std::string::npos);
  EXPECT_EQ(Call("POST", "/api/captures", R"({"kind":"wand","max_duration_s":900})").status, 422);
  EXPECT_EQ(Call("POST", "/api/captures", R"({"kind":"wand","ids":[1,1]})").status, 422);
  EXPECT_EQ(Call("POST", "/api/captures", "{nope").status, 400);
  EXPECT_EQ(Call("POST", "/api/captures", "[1]").status, 400);
  EXPECT_EQ(json::parse(Call("GET", "/api/captures").body)["captures"].size(), 0u);
}

TEST_F(CaptureRoutesTest, StillRequestsReachTheAgent) {
  const std::string id = StartBoard();
  auto asked = Call("POST", "/api/captures/" + id + "/stills", R"({"camera":"left"})");
  ASSERT_EQ(asked.status, 202) << asked.body;
  EXPECT_EQ(json::parse(asked.body)["upload"], "/api/captures/" + id + "/stills/left");
  ASSERT_EQ(sent_.size(), 1u);
  EXPECT_EQ(json::parse(sent_[0])["type"], "still");
  EXPECT_EQ(Call("POST", "/api/captures/" + id + "/stills", R"({"camera":"right"})").status, 404);
  EXPECT_EQ(Call("POST", "/api/captures/nope/stills", R"({"camera":"left"})").status, 404);
  EXPECT_EQ(Call("POST", "/api/captures/" + id + "/stills", R"({"camera":3})").status, 422);
}

TEST_F(CaptureRoutesTest, StillUploadsUseTheAgentToken) {
  const std::string id = StartBoard();
  cv::Mat image(48, 64, CV_8UC3, cv::Scalar(10, 20, 30));
  std::vector<uchar> png_bytes;
  cv::imencode(".png", image, png_bytes);
  const std::string png(png_bytes.begin(), png_bytes.end());
  const std::string path = "/api/captures/" + id + "/stills/left";

  EXPECT_EQ(Call("POST", path, png, "", "image/png").status, 401);
  EXPECT_EQ(Call("POST", path, png, "wrong-secret", "image/png").status, 401);
  EXPECT_EQ(Call("POST", path, png, routes_.token(), "image/png").status, 401);  // instructor's

  auto saved = Call("POST", path, png, "agent-secret", "image/png");
  ASSERT_EQ(saved.status, 201) << saved.body;
  EXPECT_EQ(json::parse(saved.body)["still"], "left-0001.png");
  EXPECT_TRUE(fs::exists(dir_ / "captures" / id / "left-0001.png"));

  auto big = Call("POST", path, png + std::string(64 * 1024, '\0'), "agent-secret", "image/png");
  EXPECT_EQ(big.status, 413);
  EXPECT_EQ(Call("POST", path, "hello, world", "agent-secret", "image/png").status, 422);
  EXPECT_EQ(Call("POST", path, png, "agent-secret", "text/plain").status, 422);
  EXPECT_EQ(Call("POST", "/api/captures/" + id + "/stills/right", png, "agent-secret", "image/png")
                .status,
            404);
  EXPECT_EQ(Call("POST", "/api/captures/nope/stills/left", png, "agent-secret", "image/png").status,
            404);
  auto c = json::parse(Call("GET", "/api/captures/" + id).body);
  EXPECT_EQ(c["stills"]["left"], (json{"left-0001.png"}));
}

}  // namespace
}  // namespace station::server::setup
