// Tests of the live registration: tip capture, solve against a known
// CT-from-world transform with noisy tips, bad captures, persistence, the
// fiducial list lookup, and the REST routes (401s, codes, bodies).
#include "server/registration/registration_service.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <condition_variable>
#include <fstream>
#include <mutex>
#include <random>
#include <thread>

#include "core/io/file_io.h"
#include "server/registration/registration_routes.h"
#include "server/registration/slicer_files.h"
#include "server/registration/slicer_routes.h"
#include "server/sessions/accounts.h"
#include "server/sessions/sqlite_session_store.h"
#include "server/sessions/test_util.h"

namespace station::server::registration {
namespace {

using nlohmann::json;
using sessions::testing::TempDir;

constexpr int64_t kMs = 1000;

// Beads spread over a hip-sized phantom (CT LPS mm), not coplanar.
std::vector<Fiducial> Beads() {
  return {{1, {-60, 20, -40}}, {2, {55, 25, -35}}, {3, {0, -50, -20}},
          {4, {-30, 40, 30}},  {5, {35, -10, 45}}, {6, {5, 60, -60}}};
}

core::RigidTransform KnownCtFromWorld() {
  core::RigidTransform t;
  t.rotation = (Eigen::AngleAxisd(0.4, Eigen::Vector3d::UnitZ()) *
                Eigen::AngleAxisd(-0.2, Eigen::Vector3d::UnitX()))
                   .toRotationMatrix();
  t.translation = Eigen::Vector3d(-120, 35, 260);
  return t;
}

core::PoseMessage Pose(const Eigen::Vector3d& tip, bool visible = true) {
  core::PoseMessage p;
  p.visible = visible;
  p.tip = tip;
  return p;
}

// Holds the probe on `world` for 400 ms at 30 Hz with tip noise `sigma`.
int64_t Rest(RegistrationService& s, const Eigen::Vector3d& world, int64_t t_us, double sigma,
             std::mt19937& rng) {
  std::normal_distribution<double> n(0, sigma);
  for (int i = 0; i < 12; ++i, t_us += 33 * kMs) {
    s.OnPose(Pose(world + Eigen::Vector3d(n(rng), n(rng), n(rng))), t_us);
  }
  return t_us;
}

TEST(RegistrationService, SolvesAKnownPlacementFromNoisyCaptures) {
  const unsigned seed = 7;
  std::mt19937 rng(seed);
  const core::RigidTransform truth = KnownCtFromWorld();
  int changes = 0;
  RegistrationState seen;
  RegistrationService service(Beads(), {}, [&](const RegistrationState& s) {
    ++changes;
    seen = s;
  });
  int64_t t = 10'000 * kMs;
  for (const auto& bead : Beads()) {
    t = Rest(service, truth.Inverse() * bead.ct, t, 0.3, rng);
    auto c = service.CaptureFiducial(bead.id, t);
    ASSERT_TRUE(c.ok()) << c.error().message;
    EXPECT_GE(c->samples, 9);
    // The mean of ~10 tips with 0.3 mm noise per axis: within ~0.3 mm.
    EXPECT_LT((c->world - truth.Inverse() * bead.ct).norm(), 0.5) << "seed " << seed;
  }
  auto solved = service.Solve();
  ASSERT_TRUE(solved.ok()) << solved.error().message;
  EXPECT_EQ(changes, 1);
  EXPECT_EQ(seen.source, RegistrationSource::kSolved);
  EXPECT_EQ(solved->registration.points.size(), 6u);
  EXPECT_LT(solved->registration.fre_mm, 0.4) << "seed " << seed;
  // The registration maps each bead's world position to its CT position:
  // a target error well under a millimetre over the phantom.
  for (const auto& bead : Beads()) {
    const Eigen::Vector3d mapped = solved->registration.ct_from_world * (truth.Inverse() * bead.ct);
    EXPECT_LT((mapped - bead.ct).norm(), 0.4) << "bead " << bead.id << " seed " << seed;
  }
  EXPECT_EQ(service.current().source, RegistrationSource::kSolved);
}

// Two solves at once: the views (told by OnChange) and the state in force
// must end on the same one. The first solve's OnChange is held until the
// second solve returned or 300 ms passed; unserialised, the second solve
// would overtake it and the first's late OnChange would win the views.
TEST(RegistrationService, SerialisesConcurrentSolves) {
  std::mt19937 rng(11);
  const core::RigidTransform a = KnownCtFromWorld();
  core::RigidTransform b = a;
  b.translation += Eigen::Vector3d(40, -25, 10);
  std::mutex m;
  std::condition_variable cv;
  bool first_in_change = false, second_done = false;
  int calls = 0;
  core::RigidTransform applied;  // what the views show
  RegistrationService service(Beads(), {}, [&](const RegistrationState& s) {
    std::unique_lock lock(m);
    if (calls++ == 0) {
      first_in_change = true;
      cv.notify_all();
      cv.wait_for(lock, std::chrono::milliseconds(300), [&] { return second_done; });
    }
    applied = s.registration.ct_from_world;
  });
  int64_t t = 10'000 * kMs;
  for (const auto& bead : Beads()) {
    t = Rest(service, a.Inverse() * bead.ct, t, 0.01, rng);
    ASSERT_TRUE(service.CaptureFiducial(bead.id, t).ok());
  }
  std::thread first([&] { EXPECT_TRUE(service.Solve().ok()); });
  {
    std::unique_lock lock(m);
    ASSERT_TRUE(cv.wait_for(lock, std::chrono::seconds(5), [&] { return first_in_change; }));
  }
  for (const auto& bead : Beads()) {
    t = Rest(service, b.Inverse() * bead.ct, t, 0.01, rng);
    ASSERT_TRUE(service.CaptureFiducial(bead.id, t).ok());
  }
  EXPECT_TRUE(service.Solve().ok());
  {
    std::lock_guard lock(m);
    second_done = true;
    cv.notify_all();
  }
  first.join();
  std::lock_guard lock(m);
  EXPECT_EQ(calls, 2);
  EXPECT_LT((applied.translation - service.current().registration.ct_from_world.translation).norm(),
            1e-9);
  EXPECT_LT((applied.translation - b.translation).norm(), 0.1);  // 0.01 mm tip noise
}

TEST(RegistrationService, RefusesUnknownIdsUnseenAndMovingProbes) {
  std::mt19937 rng(1);
  RegistrationService service(Beads(), {}, nullptr);
  EXPECT_FALSE(service.CaptureFiducial(99, 0).ok());
  // Nothing seen yet.
  auto unseen = service.CaptureFiducial(1, 1000 * kMs);
  ASSERT_FALSE(unseen.ok());
  EXPECT_NE(unseen.error().message.find("not seen"), std::string::npos);
  // Seen, but the last visible pose is 2 s old.
  int64_t t = Rest(service, Eigen::Vector3d(1, 2, 3), 1000 * kMs, 0.1, rng);
  EXPECT_FALSE(service.CaptureFiducial(1, t + 2000 * kMs).ok());
  // Invisible poses do not count.
  for (int i = 0; i < 12; ++i) service.OnPose(Pose({0, 0, 0}, false), t + i * 33 * kMs);
  EXPECT_FALSE(service.CaptureFiducial(1, t + 12 * 33 * kMs + 600 * kMs).ok());
  // Moving 10 mm per frame: refused as not resting on the bead.
  t = 5000 * kMs;
  for (int i = 0; i < 12; ++i, t += 33 * kMs) service.OnPose(Pose({10.0 * i, 0, 0}), t);
  auto moving = service.CaptureFiducial(1, t);
  ASSERT_FALSE(moving.ok());
  EXPECT_NE(moving.error().message.find("moved"), std::string::npos);
  // Fewer than three captures cannot be solved.
  t = Rest(service, Eigen::Vector3d(5, 5, 5), t + 1000 * kMs, 0.1, rng);
  ASSERT_TRUE(service.CaptureFiducial(1, t).ok());
  auto too_few = service.Solve();
  ASSERT_FALSE(too_few.ok());
  EXPECT_NE(too_few.error().message.find("at least 3"), std::string::npos);
}

TEST(RegistrationService, CollinearCapturesAreAnErrorAndChangeNothing) {
  std::mt19937 rng(2);
  int changes = 0;
  RegistrationService service(Beads(), {}, [&](const RegistrationState&) { ++changes; });
  int64_t t = 0;
  for (int id : {1, 2, 3}) {
    t = Rest(service, Eigen::Vector3d(10.0 * id, 0, 0), t + 1000 * kMs, 0.01, rng);
    ASSERT_TRUE(service.CaptureFiducial(id, t).ok());
  }
  EXPECT_FALSE(service.Solve().ok());
  EXPECT_EQ(changes, 0);
  EXPECT_EQ(service.current().source, RegistrationSource::kDefault);
}

TEST(RegistrationService, StatusListsFiducialsCapturesAndTheDefault) {
  std::mt19937 rng(3);
  RegistrationService service(Beads(), {}, nullptr);
  json status = service.StatusJson();
  ASSERT_EQ(status["fiducials"].size(), 6u);
  EXPECT_TRUE(status["fiducials"][0]["world"].is_null());
  EXPECT_EQ(status["source"], "default");
  EXPECT_TRUE(status["fre_mm"].is_null());
  const int64_t t = Rest(service, Eigen::Vector3d(1, 2, 3), 0, 0.05, rng);
  ASSERT_TRUE(service.CaptureFiducial(2, t).ok());
  status = service.StatusJson();
  EXPECT_NEAR(status["fiducials"][1]["world"][2].get<double>(), 3.0, 0.1);
  service.ClearCaptures();
  EXPECT_TRUE(service.StatusJson()["fiducials"][1]["world"].is_null());
  // What sessions record for the default placement.
  const json recorded = json::parse(RegistrationJson({}));
  EXPECT_EQ(recorded["source"], "default");
  EXPECT_TRUE(recorded.contains("ct_from_world"));
}

// A --registration file made without the reference (no ct_from_reference):
// pending until the reference is seen, then anchored to it, ct_from_reference
// kept in the registration in force; the default placement is never anchored.
TEST(RegistrationService, AFileRegistrationIsAnchoredAtTheReferencesFirstPose) {
  RegistrationState from_file;
  from_file.source = RegistrationSource::kFile;
  from_file.registration.ct_from_world = KnownCtFromWorld();
  RegistrationService service(Beads(), from_file, nullptr);
  service.SetReferenceTool("reference", Eigen::Vector3d::Zero());
  EXPECT_EQ(service.ReferenceJson(0)["state"], "not_registered");
  EXPECT_EQ(service.ReferenceJson(0)["pending"], true);

  core::PoseMessage ref = Pose(Eigen::Vector3d(300, -20, 40));
  ref.tool = "reference";
  ref.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitY()));
  ASSERT_TRUE(service.OnReferencePose(ref, 10 * kMs).has_value());  // the state changed
  const json reference = service.ReferenceJson(10 * kMs);
  EXPECT_EQ(reference["state"], "tracking");
  EXPECT_EQ(reference["pending"], false);
  const auto anchored = service.current().registration.ct_from_reference;
  ASSERT_TRUE(anchored.has_value());
  const core::RigidTransform world_from_ref{ref.rotation.toRotationMatrix(), ref.tip};
  const core::RigidTransform expected = KnownCtFromWorld() * world_from_ref;
  EXPECT_LT((anchored->translation - expected.translation).norm(), 1e-9);
  // At the anchoring pose the CT stays exactly where the file put it.
  const Eigen::Vector3d x(10, 20, 30);
  EXPECT_LT((service.LiveCtFromWorld() * x - KnownCtFromWorld() * x).norm(), 1e-9);

  RegistrationService by_default(Beads(), {}, nullptr);
  by_default.SetReferenceTool("reference", Eigen::Vector3d::Zero());
  by_default.OnReferencePose(ref, 0);
  EXPECT_EQ(by_default.ReferenceJson(0)["state"], "not_registered");
  EXPECT_EQ(by_default.ReferenceJson(0)["pending"], false);
  EXPECT_FALSE(by_default.current().registration.ct_from_reference.has_value());
}

// A tool set that lists the reference first: each tip is taken through the
// reference pose of its own instant, and one instant whose reference pose
// is invisible has none, even while the reference still counts as seen
// (lost_after_us): the capture says the reference was not seen rather than
// take that tip through the pose of an earlier instant.
TEST(RegistrationService, ATipIsNeverTakenThroughAnEarlierInstantsReference) {
  RegistrationService service(Beads(), {}, nullptr);
  service.SetReferenceTool("reference", Eigen::Vector3d::Zero());
  const auto instant = [&service](int k, bool reference_visible) {
    core::PoseMessage ref = Pose(Eigen::Vector3d(300, -20, 40), reference_visible);
    ref.tool = "reference";
    ref.t_us = k * 33 * kMs;
    core::PoseMessage probe = Pose(Eigen::Vector3d(10, 20, 30));
    probe.t_us = ref.t_us;
    service.OnReferencePose(ref, ref.t_us);
    service.OnPose(probe, probe.t_us);
  };
  for (int k = 0; k < 12; ++k) instant(k, true);
  ASSERT_TRUE(service.CaptureFiducial(1, 11 * 33 * kMs).ok());
  instant(12, false);
  EXPECT_EQ(service.ReferenceJson(12 * 33 * kMs)["seen"], true);  // one frame: still seen
  for (int k = 13; k < 16; ++k) instant(k, true);
  auto refused = service.CaptureFiducial(1, 15 * 33 * kMs);
  ASSERT_FALSE(refused.ok());
  EXPECT_NE(refused.error().message.find("is not seen"), std::string::npos);
}

TEST(RegistrationFile, SavedRegistrationBelongsToItsCt) {
  TempDir dir;
  const std::string path = (dir / "registration.json").string();
  auto none = LoadSolvedRegistration(path, "/ct/a");
  ASSERT_TRUE(none.ok());
  EXPECT_FALSE(none->has_value());
  core::Registration r;
  r.ct_from_world = KnownCtFromWorld();
  r.fre_mm = 0.42;
  r.points.push_back({1, {1, 2, 3}, {4, 5, 6}, 0.3});
  ASSERT_TRUE(SaveSolvedRegistration(path, r, "/ct/a").ok());
  auto same = LoadSolvedRegistration(path, "/ct/a");
  ASSERT_TRUE(same.ok() && same->has_value());
  EXPECT_NEAR((*same)->fre_mm, 0.42, 1e-12);
  EXPECT_TRUE((*same)->ct_from_world.translation.isApprox(r.ct_from_world.translation));
  auto other = LoadSolvedRegistration(path, "/ct/b");
  ASSERT_TRUE(other.ok());
  EXPECT_FALSE(other->has_value());
  std::ofstream(path) << "{not json";
  EXPECT_FALSE(LoadSolvedRegistration(path, "/ct/a").ok());
}

TEST(RegistrationFile, FiducialsAreFoundBesideTheCtOrGiven) {
  TempDir dir;
  std::filesystem::create_directories(dir / "phantom" / "dicom");
  EXPECT_TRUE(FindFiducials("", (dir / "phantom" / "dicom").string())->fiducials.empty());
  std::ofstream(dir / "phantom" / "fiducials.json")
      << R"({"points":[{"id":1,"xyz":[1,2,3]},{"id":2,"xyz":[4,5,6]}]})";
  auto found = FindFiducials("", (dir / "phantom" / "dicom").string());
  ASSERT_TRUE(found.ok());
  EXPECT_EQ(found->fiducials.size(), 2u);
  EXPECT_NE(found->source.find("fiducials.json"), std::string::npos);
  std::ofstream(dir / "bad.json") << R"({"points":[{"id":1}]})";
  auto bad = FindFiducials((dir / "bad.json").string(), "");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.error().message.find("bad.json"), std::string::npos);
}

TEST(RegistrationFile, TargetsAreReadWithClearErrors) {
  TempDir dir;
  std::filesystem::create_directories(dir / "phantom" / "dicom");
  EXPECT_TRUE(FindTargets("", (dir / "phantom" / "dicom").string())->targets.empty());
  std::ofstream(dir / "phantom" / "targets.json")
      << R"({"targets":[{"name":"femoral head centre","ct":[0,0,0]},{"name":"trochanter","ct":[-45,-5,-22]}]})";
  auto found = FindTargets("", (dir / "phantom" / "dicom").string());
  ASSERT_TRUE(found.ok()) << found.error().message;
  ASSERT_EQ(found->targets.size(), 2u);
  EXPECT_EQ(found->targets[1].name, "trochanter");
  EXPECT_DOUBLE_EQ(found->targets[1].ct.x(), -45.0);
  for (const auto& [text, expected] : std::vector<std::pair<std::string, std::string>>{
           {R"({"targets":{}})", "expected {"},
           {R"({"targets":[{"ct":[0,0,0]}]})", "targets[0].name"},
           {R"({"targets":[{"name":"a","ct":[0,0]}]})", "targets[0].ct"},
           {R"({"targets":[{"name":"a","ct":[0,"x",0]}]})", "finite numbers"}}) {
    std::ofstream(dir / "bad.json") << text;
    auto bad = FindTargets((dir / "bad.json").string(), "");
    ASSERT_FALSE(bad.ok()) << text;
    EXPECT_NE(bad.error().message.find(expected), std::string::npos) << bad.error().message;
    EXPECT_NE(bad.error().message.find("bad.json"), std::string::npos);
  }
}

class RegistrationRoutesTest : public ::testing::Test {
 protected:
  RegistrationRoutesTest() {
    store_ = std::move(sessions::SqliteSessionStore::Open(dir_ / "station.db")).value();
    sessions::AccountsOptions options;
    options.hash = sessions::PasswordHashOptions::Minimum();
    accounts_ = std::make_unique<sessions::Accounts>(*store_, options);
    STATION_CHECK(accounts_->CreateInstructor("ann", "tibia-fibula-42").ok(), "instructor");
    auto login = accounts_->Login("ann", "tibia-fibula-42", "192.0.2.1");
    STATION_CHECK(login.kind == sessions::LoginResult::Kind::kOk, login.message);
    token_ = login.token.token;
    AddRegistrationRoutes(router_, *accounts_, service_, [this] { return now_us_; });
    AddSlicerRoutes(router_, *accounts_, service_, {{"femoral head", {1.5, -2, 30}}});
  }
  server::net::HttpResponse Call(const std::string& method, const std::string& path,
                                 bool authed = true, const std::string& body = "") {
    server::net::HttpRequest r;
    r.method = method;
    r.target = path;
    r.body = body;
    STATION_CHECK(server::net::ParseTarget(path, &r.path, &r.query), "target");
    if (authed) r.headers["authorization"] = "Bearer " + token_;
    return *router_.Handle(r);
  }

  TempDir dir_;
  std::unique_ptr<sessions::SqliteSessionStore> store_;
  std::unique_ptr<sessions::Accounts> accounts_;
  RegistrationService service_{Beads(), {}, nullptr};
  server::net::Router router_;
  std::string token_;
  int64_t now_us_ = 0;
};

TEST_F(RegistrationRoutesTest, EveryRouteNeedsTheInstructor) {
  EXPECT_EQ(Call("GET", "/api/registration", false).status, 401);
  EXPECT_EQ(Call("POST", "/api/registration/fiducials/1", false).status, 401);
  EXPECT_EQ(Call("DELETE", "/api/registration/fiducials", false).status, 401);
  EXPECT_EQ(Call("POST", "/api/registration/solve", false).status, 401);
}

TEST_F(RegistrationRoutesTest, CaptureAndSolveAnswerWithClearCodes) {
  EXPECT_EQ(json::parse(Call("GET", "/api/registration").body)["fiducials"].size(), 6u);
  EXPECT_EQ(Call("POST", "/api/registration/fiducials/abc").status, 400);
  EXPECT_EQ(Call("POST", "/api/registration/fiducials/42").status, 404);
  const auto unseen = Call("POST", "/api/registration/fiducials/1");
  EXPECT_EQ(unseen.status, 409);
  EXPECT_NE(json::parse(unseen.body)["error"].get<std::string>().find("not seen"),
            std::string::npos);
  EXPECT_EQ(Call("POST", "/api/registration/solve").status, 422);
  // Rest the probe on each bead (placed by a known transform), capture, solve.
  const core::RigidTransform truth = KnownCtFromWorld();
  for (const auto& bead : Beads()) {
    // A second on the way to the bead, then 10 poses resting on it.
    now_us_ += 1'000'000;
    for (int i = 0; i < 10; ++i, now_us_ += 33 * kMs) {
      service_.OnPose(Pose(truth.Inverse() * bead.ct), now_us_);
    }
    const auto captured = Call("POST", "/api/registration/fiducials/" + std::to_string(bead.id));
    ASSERT_EQ(captured.status, 200) << captured.body;
    EXPECT_EQ(json::parse(captured.body)["id"], bead.id);
  }
  const auto solved = Call("POST", "/api/registration/solve");
  ASSERT_EQ(solved.status, 200) << solved.body;
  const json body = json::parse(solved.body);
  EXPECT_LT(body["fre_mm"].get<double>(), 1e-6);
  EXPECT_LT(body["predicted_tre_mm"].get<double>(), 1e-6);
  EXPECT_EQ(body["points"].size(), 6u);
  auto parsed = core::ParseRegistration(solved.body, "solve answer");
  ASSERT_TRUE(parsed.ok()) << parsed.error().message;
  EXPECT_TRUE(parsed->ct_from_world.translation.isApprox(truth.translation, 1e-6));
  EXPECT_EQ(json::parse(Call("GET", "/api/registration").body)["source"], "solved");
  EXPECT_EQ(Call("DELETE", "/api/registration/fiducials").status, 200);
}

TEST_F(RegistrationRoutesTest, SlicerFilesGoOutAndFiducialsComeIn) {
  for (const char* path : {"/api/registration/fiducials.mrk.json",
                           "/api/registration/fiducials.fcsv", "/api/registration/targets.mrk.json",
                           "/api/registration/targets.fcsv", "/api/registration/transform.tfm"}) {
    EXPECT_EQ(Call("GET", path, false).status, 401) << path;
    EXPECT_EQ(Call("GET", path).status, 200) << path;
  }
  EXPECT_EQ(Call("PUT", "/api/registration/fiducials?format=fcsv", false).status, 401);
  // The exported list reads back as the CT's beads.
  auto exported = ParseMarkupsJson(Call("GET", "/api/registration/fiducials.mrk.json").body, "x");
  ASSERT_TRUE(exported.ok()) << exported.error().message;
  ASSERT_EQ(exported->size(), Beads().size());
  EXPECT_EQ((*exported)[0].label, "F-" + std::to_string(Beads()[0].id));
  EXPECT_EQ((*exported)[0].lps, Beads()[0].ct);
  auto targets = ParseFcsv(Call("GET", "/api/registration/targets.fcsv").body, "t");
  ASSERT_TRUE(targets.ok());
  EXPECT_EQ((*targets)[0].label, "femoral head");
  // An upload (RAS, as Slicer may save it) replaces the list in LPS.
  const std::string fcsv =
      "# CoordinateSystem = RAS\n1,-10,-20,30,0,0,0,1,1,1,0,F-7,,\n2,1,2,3,0,0,0,1,1,1,0,F-8,,\n"
      "3,0,5,9,0,0,0,1,1,1,0,F-9,,\n";
  const auto uploaded = Call("PUT", "/api/registration/fiducials?format=fcsv", true, fcsv);
  ASSERT_EQ(uploaded.status, 200) << uploaded.body;
  const auto list = json::parse(uploaded.body)["fiducials"];
  ASSERT_EQ(list.size(), 3u);
  EXPECT_EQ(list[0]["id"], 7);
  EXPECT_EQ(list[0]["ct"], json({10.0, 20.0, 30.0}));
  EXPECT_EQ(Call("POST", "/api/registration/fiducials/1").status, 404);  // the old ids are gone
  EXPECT_EQ(Call("PUT", "/api/registration/fiducials?format=xml", true, fcsv).status, 400);
  const auto bad = Call("PUT", "/api/registration/fiducials?format=mrk.json", true, "{}");
  EXPECT_EQ(bad.status, 400);
  EXPECT_NE(json::parse(bad.body)["error"].get<std::string>().find("markups"), std::string::npos);
}

}  // namespace
}  // namespace station::server::registration
