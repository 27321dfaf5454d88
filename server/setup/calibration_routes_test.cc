// The calibration routes through the server's router (no sockets): 401
// without a token, the solve -> job -> accept -> history -> rollback flow on
// a synthetic wand capture, and each error status (400, 404, 409, 422).
#include "server/setup/calibration_routes.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "server/setup/calibration_test_util.h"
#include "server/setup/route_test_support.h"

namespace station::server::setup {
namespace {

using nlohmann::json;
using server::net::HttpRequest;
using server::net::HttpResponse;
using ::testing::HasSubstr;

class CalibrationRoutesTest : public testing::ServiceFixture {
 protected:
  void SetUp() override {
    routes_ = std::make_unique<testing::InstructorRoutes>(data_ / "station.db");
    AddCalibrationRoutes(routes_->router(), routes_->accounts(), Service());
  }
  void TearDown() override {
    service_.reset();  // before the accounts the routes hold
  }

  HttpResponse Call(const std::string& method, const std::string& target,
                    const std::string& body = "", std::optional<std::string> token = {}) {
    return routes_->Call(method, target, body, std::move(token));
  }
  static std::string Error(const HttpResponse& r) { return testing::InstructorRoutes::Error(r); }

  std::unique_ptr<testing::InstructorRoutes> routes_;
};

TEST_F(CalibrationRoutesTest, InstructorOnly) {
  for (const auto& [method, path] : std::vector<std::pair<std::string, std::string>>{
           {"POST", "/api/calibration/solve"},
           {"GET", "/api/calibration/jobs/job-1"},
           {"POST", "/api/calibration/jobs/job-1/cancel"},
           {"POST", "/api/calibration/jobs/job-1/accept"},
           {"GET", "/api/calibration/history"},
           {"POST", "/api/calibration/rollback"},
           {"PUT", "/api/cameras/left/intrinsics"},
           {"GET", "/api/calibration/intrinsics"}}) {
    EXPECT_EQ(Call(method, path, "{}", std::string()).status, 401) << path;
    EXPECT_EQ(Call(method, path, "{}", std::string("wrong")).status, 401) << path;
  }
}

// The whole flow on a synthetic wand capture.
TEST_F(CalibrationRoutesTest, SolveJobAcceptHistoryRollback) {
  for (const auto& cam : rig_) {
    const auto r = Call("PUT", "/api/cameras/" + cam.name() + "/intrinsics",
                        core::EncodeCameraIntrinsics({cam.name(), cam.intrinsics(), 0.2}));
    ASSERT_EQ(r.status, 200) << r.body;
  }
  EXPECT_EQ(json::parse(Call("GET", "/api/calibration/intrinsics").body)["cameras"].size(), 2u);
  testing::WriteCapture(data_, "wand-1",
                        station::testing::WandRecording(rig_, testing::kWandMm, 300, 0.3, 11));
  auto r = Call("POST", "/api/calibration/solve",
                R"({"kind":"wand","capture":"wand-1","wand_length_mm":250})");
  ASSERT_EQ(r.status, 202) << r.body;
  const std::string job = json::parse(r.body)["job"];
  Service().WaitIdle();
  r = Call("GET", "/api/calibration/jobs/" + job);
  ASSERT_EQ(r.status, 200);
  json j = json::parse(r.body);
  EXPECT_EQ(j["state"], "done") << r.body;
  for (const char* key : {"job", "kind", "state", "progress", "error", "result", "card"}) {
    EXPECT_TRUE(j.contains(key)) << key;
  }
  EXPECT_EQ(Call("POST", "/api/calibration/jobs/" + job + "/cancel").status, 409);
  r = Call("POST", "/api/calibration/jobs/" + job + "/accept");
  ASSERT_EQ(r.status, 200) << r.body;
  const json entry = json::parse(r.body)["entry"];
  for (const char* key : {"id", "created_utc", "kind", "card", "source_job", "files"}) {
    EXPECT_TRUE(entry.contains(key)) << key;
  }
  EXPECT_EQ(entry["source_job"], job);
  EXPECT_EQ(InForce().cameras.size(), 2u);
  r = Call("GET", "/api/calibration/history");
  ASSERT_EQ(r.status, 200);
  j = json::parse(r.body);
  EXPECT_EQ(j["current"], entry["id"]);
  ASSERT_EQ(j["entries"].size(), 1u);
  r = Call("POST", "/api/calibration/rollback", json{{"id", entry["id"]}}.dump());
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_EQ(json::parse(r.body)["entry"]["id"], entry["id"]);
}

TEST_F(CalibrationRoutesTest, ErrorsHaveTheirStatuses) {
  testing::WriteCapture(data_, "wand-1",
                        station::testing::WandRecording(rig_, testing::kWandMm, 40, 0.3, 11));
  // 400: not JSON; 422: bad options, naming the field.
  EXPECT_EQ(Call("POST", "/api/calibration/solve", "{nope").status, 400);
  auto r = Call("POST", "/api/calibration/solve", R"({"kind":"wand","capture":"wand-1"})");
  EXPECT_EQ(r.status, 422);
  EXPECT_THAT(Error(r), HasSubstr("wand_length_mm"));
  r = Call("POST", "/api/calibration/solve",
           R"({"kind":"wand","capture":"wand-1","wand_length_mm":250,"ids":[1,1]})");
  EXPECT_EQ(r.status, 422);
  EXPECT_THAT(Error(r), HasSubstr("\"ids\""));
  // 404: unknown capture, job, entry.
  r = Call("POST", "/api/calibration/solve",
           R"({"kind":"wand","capture":"nope","wand_length_mm":250})");
  EXPECT_EQ(r.status, 404);
  EXPECT_THAT(Error(r), HasSubstr("no capture 'nope'"));
  EXPECT_EQ(Call("GET", "/api/calibration/jobs/job-42").status, 404);
  EXPECT_EQ(Call("POST", "/api/calibration/jobs/job-42/accept").status, 404);
  EXPECT_EQ(Call("POST", "/api/calibration/rollback", R"({"id":"wand-1"})").status, 404);
  EXPECT_EQ(Call("POST", "/api/calibration/rollback", R"({})").status, 422);
  // 409: a capture still recording; accepting a failed job (no intrinsics).
  recording_capture_ = "wand-1";
  EXPECT_EQ(Call("POST", "/api/calibration/solve",
                 R"({"kind":"wand","capture":"wand-1","wand_length_mm":250})")
                .status,
            409);
  recording_capture_.clear();
  r = Call("POST", "/api/calibration/solve",
           R"({"kind":"wand","capture":"wand-1","wand_length_mm":250})");
  ASSERT_EQ(r.status, 202);
  Service().WaitIdle();
  const std::string job = json::parse(r.body)["job"];
  r = Call("POST", "/api/calibration/jobs/" + job + "/accept");
  EXPECT_EQ(r.status, 409);
  EXPECT_THAT(Error(r), HasSubstr("not done (failed)"));
  // PUT intrinsics: a bad file is 422 naming the field, a wrong camera 422.
  r = Call("PUT", "/api/cameras/left/intrinsics",
           R"({"name":"left","width":-3,"height":10,"K":[[1,0,0],[0,1,0],[0,0,1]]})");
  EXPECT_EQ(r.status, 422);
  EXPECT_THAT(Error(r), HasSubstr("width"));
  r = Call("PUT", "/api/cameras/left/intrinsics",
           core::EncodeCameraIntrinsics({"right", rig_[0].intrinsics(), 0.2}));
  EXPECT_EQ(r.status, 422);
  EXPECT_THAT(Error(r), HasSubstr("not 'left'"));
}

}  // namespace
}  // namespace station::server::setup
