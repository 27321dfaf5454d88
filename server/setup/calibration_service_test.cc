// The calibration service on synthetic captures of the calib tests' rig:
// a wand job solves and its accept puts the true cameras in force (the same
// calibration and card as the `calib` CLI), cancel, bad inputs with nothing
// written, history and rollback, a failed accept, pivot and intrinsics jobs.
#include "server/setup/calibration_service.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cstdlib>
#include <future>
#include <memory>
#include <random>

#include "calib/card.h"
#include "core/rigid_transform.h"
#include "server/setup/calibration_test_util.h"

namespace station::server::setup {
namespace {

using nlohmann::json;
using testing::FilesUnder;
using ::testing::HasSubstr;
using testing::kWandMm;
using testing::WriteCapture;

json WandRequest(const std::string& capture, double length = kWandMm) {
  return {{"kind", "wand"}, {"capture", capture}, {"wand_length_mm", length}};
}

class CalibrationServiceTest : public testing::ServiceFixture {
 protected:
  // A 300-instant wand wave seen by both cameras, 0.3 px noise.
  void WriteWand(const std::string& id, unsigned seed, int visible_cameras = -1) {
    WriteCapture(
        data_, id,
        station::testing::WandRecording(rig_, kWandMm, 300, 0.3, seed, false, visible_cameras));
  }
  // Camera c of `calibration` against the truth, world = camera 0 (the
  // wand solve's reference): centre error (mm) and rotation error (deg).
  std::pair<double, double> ErrorOf(const core::Calibration& calibration, size_t c) const {
    const core::RigidTransform truth =
        rig_[c].camera_from_world() * rig_[0].camera_from_world().Inverse();
    const core::Camera* got = calibration.Find(rig_[c].name());
    STATION_CHECK(got != nullptr, "camera missing");
    return {(got->CentreInWorld() - truth.Inverse().translation).norm(),
            core::RotationAngleDeg(got->camera_from_world().rotation, truth.rotation)};
  }
  std::vector<std::string> HistoryFiles() { return FilesUnder(data_ / "calibration"); }
};

// The solve runs as a job with progress, its card passes, and accept hands
// the hook cameras within 1 mm and 0.1 deg of the truth (0.3 px noise; the
// calib tests' bound for the same rig), saved as an entry in force.
TEST_F(CalibrationServiceTest, WandJobSolvesAndAcceptPutsTheTrueCamerasInForce) {
  KeepTrueIntrinsics();
  WriteWand("wand-1", 11);
  const json job = RunJob(WandRequest("wand-1"));
  ASSERT_EQ(job["state"], "done") << job.dump(2);
  EXPECT_EQ(job["kind"], "wand");
  EXPECT_EQ(job["capture"], "wand-1");
  EXPECT_GE(job["progress"].size(), 3u);
  EXPECT_EQ(job["card"]["command"], "wand");
  EXPECT_TRUE(job["card"]["pass"].get<bool>()) << job["card"].dump(2);
  EXPECT_EQ(job["result"]["reference"], "cam0");
  EXPECT_LT(std::abs(job["result"]["length_mean_error_mm"].get<double>()), 0.1);

  auto entry = Service().Accept(job["job"]);
  ASSERT_TRUE(entry.ok()) << entry.error().message;
  const core::Calibration applied = InForce();
  ASSERT_EQ(applied.cameras.size(), 2u);
  for (size_t c = 0; c < 2; ++c) {
    const auto [centre_mm, rotation_deg] = ErrorOf(applied, c);
    EXPECT_LT(centre_mm, 1.0) << rig_[c].name();
    EXPECT_LT(rotation_deg, 0.1) << rig_[c].name();
  }
  ASSERT_EQ(applied_cards_.size(), 1u);
  EXPECT_EQ(applied_cards_[0]["command"], "wand");
  EXPECT_EQ(entry->kind, "wand");
  EXPECT_EQ(entry->files, (std::vector<std::string>{"calibration.json", "calibration.card.json"}));
  EXPECT_EQ(Service().store().Current(Slot::kCalibration), entry->id);
  // The saved files: the calibration in force and its card naming it.
  auto saved = core::LoadCalibration(data_ / "calibration" / entry->id / "calibration.json");
  ASSERT_TRUE(saved.ok()) << saved.error().message;
  EXPECT_EQ(core::EncodeCalibration(*saved), core::EncodeCalibration(applied));
  auto card_text = core::ReadTextFile(data_ / "calibration" / entry->id / "calibration.card.json");
  ASSERT_TRUE(card_text.ok());
  auto card = calib::ParseCard(*card_text, "card");
  ASSERT_TRUE(card.ok()) << card.error().message;
  EXPECT_THAT(card->output, HasSubstr(entry->id + "/calibration.json"));
  EXPECT_EQ(card->inputs.front().role, "recording");
  EXPECT_EQ(card->inputs.front().sha256.size(), 64u);
  // A second accept answers the same entry and changes nothing.
  auto again = Service().Accept(job["job"]);
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(again->id, entry->id);
  EXPECT_EQ(applied_cards_.size(), 1u);
  // Live events: job progress, then the accept.
  const auto events = Events();
  ASSERT_FALSE(events.empty());
  EXPECT_EQ(events.back()["type"], "calibration");
  EXPECT_EQ(events.back()["event"], "accepted");
  EXPECT_EQ(events.back()["entry"]["id"], entry->id);
}

// The job writes what `calib wand` writes for the same recording and
// intrinsics: the same calibration and the same card summary.
TEST_F(CalibrationServiceTest, WandJobMatchesTheCli) {
  const char* bin = std::getenv("STATION_BINARY_DIR");
  const std::filesystem::path build =
      bin ? std::filesystem::path(bin)
          : std::filesystem::read_symlink("/proc/self/exe").parent_path().parent_path();
  const std::filesystem::path exe = build / "bin" / "calib";
  ASSERT_TRUE(std::filesystem::exists(exe)) << exe;
  KeepTrueIntrinsics();
  WriteWand("wand-1", 12);
  const json job = RunJob(WandRequest("wand-1"));
  ASSERT_EQ(job["state"], "done") << job.dump(2);
  auto entry = Service().Accept(job["job"]);
  ASSERT_TRUE(entry.ok()) << entry.error().message;

  const std::filesystem::path out = data_ / "cli";
  std::filesystem::create_directories(out);
  const std::string command =
      exe.string() + " wand --recording " + (data_ / "captures" / "wand-1.jsonl").string() +
      " --wand-length 250 --intrinsics " + (data_ / "intrinsics" / "cam0.cam.json").string() +
      " --intrinsics " + (data_ / "intrinsics" / "cam1.cam.json").string() + " -o " +
      (out / "calibration.json").string() + " >/dev/null 2>&1";
  ASSERT_EQ(std::system(command.c_str()), 0) << command;
  auto cli = core::LoadCalibration(out / "calibration.json");
  ASSERT_TRUE(cli.ok()) << cli.error().message;
  auto ours = core::LoadCalibration(data_ / "calibration" / entry->id / "calibration.json");
  ASSERT_TRUE(ours.ok());
  ASSERT_EQ(cli->cameras.size(), ours->cameras.size());
  for (size_t c = 0; c < cli->cameras.size(); ++c) {
    EXPECT_LT((cli->cameras[c].CentreInWorld() - ours->cameras[c].CentreInWorld()).norm(), 1e-6);
  }
  auto cli_card = calib::ParseCard(*core::ReadTextFile(out / "calibration.card.json"), "cli");
  ASSERT_TRUE(cli_card.ok());
  EXPECT_EQ(entry->card["summary"].get<std::vector<std::string>>(), cli_card->summary);
  EXPECT_EQ(entry->card["command"], "wand");
  EXPECT_EQ(entry->card["pass"].get<bool>(), cli_card->pass);
}

// A cancel asked for while the job runs stops it at its next progress
// line: state cancelled, nothing to accept, nothing written.
TEST_F(CalibrationServiceTest, CancelStopsTheJob) {
  KeepTrueIntrinsics();
  WriteWand("wand-1", 11);
  on_event_ = [this](const json& event) {
    if (event["event"] == "job" && event["state"] == "running" && !event["progress"].empty()) {
      EXPECT_TRUE(Service().Cancel(event["job"]).ok());
    }
  };
  auto id = Service().Solve(WandRequest("wand-1"));
  ASSERT_TRUE(id.ok()) << id.error().message;
  Service().WaitIdle();
  const json job = *Service().Job(*id);
  EXPECT_EQ(job["state"], "cancelled") << job.dump(2);
  EXPECT_EQ(job["progress"].size(), 1u);  // stopped right after the first line
  auto accept = Service().Accept(*id);
  ASSERT_FALSE(accept.ok());
  EXPECT_EQ(accept.error().code, core::ErrorCode::kConflict);
  EXPECT_TRUE(HistoryFiles().empty());
  EXPECT_TRUE(applied_cards_.empty());
  // A finished job cannot be cancelled; an unknown one is not found.
  EXPECT_EQ(Service().Cancel(*id).error().code, core::ErrorCode::kConflict);
  EXPECT_EQ(Service().Cancel("job-99").error().code, core::ErrorCode::kNotFound);
}

// One job at a time: a second solve while the first runs is a conflict.
TEST_F(CalibrationServiceTest, SecondSolveWhileOneRunsIsAConflict) {
  KeepTrueIntrinsics();
  WriteWand("wand-1", 11);
  std::promise<void> release;
  // Captured by value: the service's worker may still send events while the
  // fixture tears down, after this test's locals are gone.
  std::shared_future<void> released = release.get_future().share();
  auto held = std::make_shared<std::atomic<bool>>(false);
  on_event_ = [released, held](const json& event) {
    if (event["event"] == "job" && !event["progress"].empty() && !held->exchange(true)) {
      released.wait();  // hold the worker inside the first job
    }
  };
  auto first = Service().Solve(WandRequest("wand-1"));
  ASSERT_TRUE(first.ok());
  while (!*held) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  auto second = Service().Solve(WandRequest("wand-1"));
  ASSERT_FALSE(second.ok());
  EXPECT_EQ(second.error().code, core::ErrorCode::kConflict);
  EXPECT_THAT(second.error().message, HasSubstr(*first));
  // Accepting a job that is still running: not done.
  EXPECT_EQ(Service().Accept(*first).error().code, core::ErrorCode::kConflict);
  release.set_value();
  Service().WaitIdle();
  EXPECT_EQ((*Service().Job(*first))["state"], "done");
  EXPECT_TRUE(Service().Solve(WandRequest("wand-1")).ok());
  Service().WaitIdle();
}

// Bad input answered with a clear error, nothing written, the calibration
// in force unchanged.
TEST_F(CalibrationServiceTest, BadWandInputsAreClearErrorsAndWriteNothing) {
  KeepTrueIntrinsics();
  const std::string before = core::EncodeCalibration(InForce());
  // One camera only: the wand seen by cam0 alone, and a recording of cam0 alone.
  WriteWand("one-sees", 11, /*visible_cameras=*/1);
  json job = RunJob(WandRequest("one-sees"));
  EXPECT_EQ(job["state"], "failed");
  EXPECT_THAT(job["error"].get<std::string>(), HasSubstr("only camera 'cam0' saw both wand"));
  auto frames = station::testing::WandRecording(rig_, kWandMm, 100, 0.3, 11);
  std::erase_if(frames, [](const core::FrameMessage& f) { return f.camera != "cam0"; });
  WriteCapture(data_, "one-camera", frames);
  job = RunJob(WandRequest("one-camera"));
  EXPECT_EQ(job["state"], "failed");
  EXPECT_THAT(job["error"].get<std::string>(), HasSubstr("frames of one camera only ('cam0')"));
  // A wand too short for the 500 mm workspace: refused before any job.
  WriteCapture(data_, "short-wand", station::testing::WandRecording(rig_, 30.0, 300, 0.3, 11));
  auto short_wand = Service().Solve(WandRequest("short-wand", 30.0));
  ASSERT_FALSE(short_wand.ok());
  EXPECT_EQ(short_wand.error().code, core::ErrorCode::kInvalidArgument);
  EXPECT_THAT(short_wand.error().message, HasSubstr("too short for the 500"));
  EXPECT_THAT(short_wand.error().message, HasSubstr("wand_length_mm"));
  // Unknown capture, a capture still recording, bad options naming the field.
  EXPECT_EQ(Service().Solve(WandRequest("nope")).error().code, core::ErrorCode::kNotFound);
  recording_capture_ = "one-sees";
  EXPECT_EQ(Service().Solve(WandRequest("one-sees")).error().code, core::ErrorCode::kConflict);
  auto bad = Service().Solve({{"kind", "wand"}, {"capture", "one-sees"}, {"wand_length_mm", "x"}});
  EXPECT_THAT(bad.error().message, HasSubstr("\"wand_length_mm\" must be a number"));
  bad = Service().Solve({{"kind", "wand"}, {"capture", "x"}, {"wand_lenght_mm", 250}});
  EXPECT_THAT(bad.error().message, HasSubstr("unknown option \"wand_lenght_mm\""));
  bad = Service().Solve({{"kind", "wand"}, {"capture", "../etc"}, {"wand_length_mm", 250}});
  EXPECT_THAT(bad.error().message, HasSubstr("\"capture\" must be a capture id"));
  bad = Service().Solve({{"kind", "magic"}, {"capture", "x"}});
  EXPECT_THAT(bad.error().message, HasSubstr("unknown kind \"magic\""));
  EXPECT_TRUE(HistoryFiles().empty());
  EXPECT_EQ(core::EncodeCalibration(InForce()), before);
}

// A camera without kept intrinsics is named; the job fails before solving.
TEST_F(CalibrationServiceTest, WandWithoutIntrinsicsNamesTheCamera) {
  auto put = Service().PutIntrinsics(
      "cam0", core::EncodeCameraIntrinsics({"cam0", rig_[0].intrinsics(), 0.2}));
  ASSERT_TRUE(put.ok());
  WriteWand("wand-1", 11);
  const json job = RunJob(WandRequest("wand-1"));
  EXPECT_EQ(job["state"], "failed");
  EXPECT_THAT(job["error"].get<std::string>(), HasSubstr("no intrinsics for camera 'cam1'"));
  EXPECT_TRUE(HistoryFiles().empty());
}

// Two accepted wand solves, then a rollback to the first: the hook gets the
// first calibration again, the pointer follows, and both survive a restart.
TEST_F(CalibrationServiceTest, HistoryKeepsEntriesAndRollbackSwitchesBack) {
  KeepTrueIntrinsics();
  WriteWand("wand-1", 11);
  WriteWand("wand-2", 12);
  auto first = Service().Accept(RunJob(WandRequest("wand-1"))["job"]);
  ASSERT_TRUE(first.ok()) << first.error().message;
  const std::string first_text = core::EncodeCalibration(InForce());
  auto second = Service().Accept(RunJob(WandRequest("wand-2"))["job"]);
  ASSERT_TRUE(second.ok()) << second.error().message;
  EXPECT_NE(core::EncodeCalibration(InForce()), first_text);
  json history = Service().History();
  ASSERT_EQ(history["entries"].size(), 2u);
  EXPECT_EQ(history["entries"][0]["id"], second->id);  // newest first
  EXPECT_EQ(history["current"], second->id);
  EXPECT_TRUE(history["current_tool"].is_null());

  auto back = Service().Rollback(first->id);
  ASSERT_TRUE(back.ok()) << back.error().message;
  EXPECT_EQ(core::EncodeCalibration(InForce()), first_text);
  EXPECT_EQ(applied_cards_.back()["summary"], first->card["summary"]);
  EXPECT_EQ(Service().History()["current"], first->id);
  EXPECT_EQ(Events().back()["event"], "rolled_back");
  EXPECT_EQ(Service().Rollback("wand-19991231-000000").error().code, core::ErrorCode::kNotFound);

  service_.reset();  // a restart reads the history and its pointer back
  history = Service().History();
  EXPECT_EQ(history["entries"].size(), 2u);
  EXPECT_EQ(history["current"], first->id);
  EXPECT_EQ(Service().store().CurrentFile(Slot::kCalibration),
            data_ / "calibration" / first->id / "calibration.json");
}

// A hook that refuses the result: no entry, the pointer and what is in
// force unchanged; the same job can be accepted once the hook agrees.
TEST_F(CalibrationServiceTest, FailedAcceptLeavesTheCalibrationInForce) {
  KeepTrueIntrinsics();
  WriteWand("wand-1", 11);
  const std::string before = core::EncodeCalibration(InForce());
  const json job = RunJob(WandRequest("wand-1"));
  apply_error_ = "the pipeline refused it";
  auto refused = Service().Accept(job["job"]);
  ASSERT_FALSE(refused.ok());
  EXPECT_THAT(refused.error().message, HasSubstr("refused"));
  EXPECT_TRUE(HistoryFiles().empty());
  EXPECT_FALSE(Service().store().Current(Slot::kCalibration).has_value());
  EXPECT_EQ(core::EncodeCalibration(InForce()), before);
  apply_error_.clear();
  EXPECT_TRUE(Service().Accept(job["job"]).ok());
}

// Pivot about a divot with the tool in force's tip wrong by 8 mm: the job
// finds the true tip (the thesis probe's, at the tool origin) and accept
// puts the new tool.json in force.
TEST_F(CalibrationServiceTest, PivotJobFindsTheTipAndAcceptSetsTheTool) {
  const station::testing::Rig rig = station::testing::MakeRig(station::testing::CalibRigOptions(2));
  in_force_ = station::testing::RigCalibration(rig);
  tool_.tip_in_tool = Eigen::Vector3d(8, 0, 0);
  std::mt19937 rng(5);
  const auto poses =
      station::testing::PivotToolPoses(core::ThesisProbe(), rig.workspace_centre, 80, 30.0, rng);
  WriteCapture(data_, "pivot-1",
               station::testing::RecordTool(rig, core::ThesisProbe(), poses, 0.2, rng));
  const json job = RunJob({{"kind", "pivot"}, {"capture", "pivot-1"}});
  ASSERT_EQ(job["state"], "done") << job.dump(2);
  const Eigen::Vector3d tip(job["result"]["tip_mm"][0], job["result"]["tip_mm"][1],
                            job["result"]["tip_mm"][2]);
  EXPECT_LT(tip.norm(), 0.5) << tip.transpose();
  EXPECT_EQ(job["card"]["command"], "pivot");
  auto entry = Service().Accept(job["job"]);
  ASSERT_TRUE(entry.ok()) << entry.error().message;
  EXPECT_EQ(tools_applied_, 1);
  EXPECT_LT(tool_.tip_in_tool.norm(), 0.5);
  EXPECT_EQ(entry->files.front(), "tool.json");
  EXPECT_EQ(Service().History()["current_tool"], entry->id);
  EXPECT_FALSE(Service().store().Current(Slot::kCalibration).has_value());
  auto saved = core::LoadTool(data_ / "calibration" / entry->id / "tool.json");
  ASSERT_TRUE(saved.ok());
  EXPECT_LT((saved->tip_in_tool - tool_.tip_in_tool).norm(), 1e-6);
}

// Intrinsics from a board capture's stills (OpenCV's sample chessboards
// as left-NNNN.jpg): the reference fx = 535.9 px; accept keeps them for
// the next wand solve, as PUT does.
TEST_F(CalibrationServiceTest, IntrinsicsJobFromBoardStills) {
  const std::filesystem::path samples = "/usr/share/doc/opencv-doc/examples/data";
  const std::filesystem::path stills = data_ / "captures" / "board-1";
  std::filesystem::create_directories(stills);
  int n = 0;
  for (int i = 1; i <= 14; ++i) {
    const auto src = samples / ((i < 10 ? "left0" : "left") + std::to_string(i) + ".jpg");
    if (!std::filesystem::exists(src)) continue;
    std::filesystem::copy_file(src, stills / ("left-000" + std::to_string(++n) + ".jpg"));
  }
  if (n < 10) GTEST_SKIP() << "opencv-doc sample images not installed (" << samples << ")";
  const json job = RunJob({{"kind", "intrinsics"},
                           {"capture", "board-1"},
                           {"camera", "left"},
                           {"fix_aspect_ratio", true},
                           {"board", {{"cols", 9}, {"rows", 6}, {"square_mm", 25}}}});
  ASSERT_EQ(job["state"], "done") << job.dump(2);
  EXPECT_NEAR(job["result"]["K"][0][0].get<double>(), 535.9, 2.0);
  EXPECT_EQ(job["result"]["images"].size(), static_cast<size_t>(n));
  EXPECT_EQ(job["card"]["command"], "intrinsics");
  EXPECT_GE(job["progress"].size(), static_cast<size_t>(n));
  auto entry = Service().Accept(job["job"]);
  ASSERT_TRUE(entry.ok()) << entry.error().message;
  EXPECT_EQ(entry->camera, "left");
  EXPECT_EQ(entry->files.front(), "left.cam.json");
  EXPECT_TRUE(Service().KeptIntrinsicsJson()["cameras"].contains("left"));
  EXPECT_TRUE(applied_cards_.empty());  // nothing hot-swapped
  // No stills of another camera: refused before any job.
  auto none = Service().Solve({{"kind", "intrinsics"},
                               {"capture", "board-1"},
                               {"camera", "right"},
                               {"board", {{"cols", 9}, {"rows", 6}, {"square_mm", 25}}}});
  ASSERT_FALSE(none.ok());
  EXPECT_THAT(none.error().message, HasSubstr("0 stills of camera 'right'"));
}

// The frame and verification steps whose library calls are not in this
// build fail with a clear line (and nothing is written).
// A frame solve on a capture that shows no frame (a wand wave) fails with
// calib's reason and keeps nothing; without a frame given nor a default one
// it is refused at once.
TEST_F(CalibrationServiceTest, AFrameSolveOnAWandCaptureFailsClearly) {
  WriteWand("frame-1", 11);
  json job =
      RunJob({{"kind", "frame"},
              {"capture", "frame-1"},
              {"frame", json::parse(core::EncodePointSet(station::testing::ThesisFrame()))}});
  EXPECT_EQ(job["state"], "failed");
  EXPECT_FALSE(job["error"].get<std::string>().empty());
  auto no_default = Service().Solve({{"kind", "frame"}, {"capture", "frame-1"}});
  EXPECT_THAT(no_default.error().message, HasSubstr("no default frame"));
  EXPECT_TRUE(HistoryFiles().empty());
}

// PUT intrinsics: parsed with core's codec, the file's camera must be the
// route's; a bad file keeps nothing.
TEST_F(CalibrationServiceTest, PutIntrinsicsValidates) {
  const std::string cam0 = core::EncodeCameraIntrinsics({"cam0", rig_[0].intrinsics(), 0.2});
  EXPECT_TRUE(Service().PutIntrinsics("cam0", cam0).ok());
  auto other = Service().PutIntrinsics("cam1", cam0);
  ASSERT_FALSE(other.ok());
  EXPECT_THAT(other.error().message, HasSubstr("for camera 'cam0', not 'cam1'"));
  auto broken = Service().PutIntrinsics(
      "cam1", R"({"name":"cam1","width":-3,"height":10,"K":[[1,0,0],[0,1,0],[0,0,1]]})");
  ASSERT_FALSE(broken.ok());
  EXPECT_THAT(broken.error().message, HasSubstr("width"));
  EXPECT_FALSE(Service().PutIntrinsics("../x", cam0).ok());
  EXPECT_EQ(FilesUnder(data_ / "intrinsics"), std::vector<std::string>{"cam0.cam.json"});
}

// The verification's latency test reads the capture-to-pose latencies the
// capture service kept beside each recording (<id>.latency.json); without
// them it is "not run", saying why. The card names the calibration checked.
TEST_F(CalibrationServiceTest, VerificationTimesThePosesKeptBesideItsCaptures) {
  WriteCapture(data_, "verify-wand", station::testing::WandRecording(rig_, kWandMm, 60, 0.2, 3));
  const json request = {
      {"kind", "verify"}, {"captures", {{"wand", "verify-wand"}}}, {"wand_length_mm", kWandMm}};
  json job = RunJob(request);
  ASSERT_EQ(job["state"], "done") << job.dump();
  const json& untimed = job["result"]["tests"][3];
  EXPECT_EQ(untimed["name"], "latency");
  EXPECT_EQ(untimed["run"], false);
  EXPECT_THAT(untimed["summary"].get<std::string>(),
              HasSubstr("no tool pose was produced while the verification captures recorded"));
  EXPECT_EQ(job["result"]["tests"][1]["run"], true);  // the wand length, from the same capture

  json latencies = json::array();
  for (int ms = 10; ms <= 29; ++ms) latencies.push_back(ms * 1000);  // 10..29 ms
  ASSERT_TRUE(core::WriteFileAtomic(data_ / "captures" / "verify-wand.latency.json",
                                    json{{"latencies_us", latencies}}.dump())
                  .ok());
  job = RunJob(request);
  ASSERT_EQ(job["state"], "done") << job.dump();
  const json& timed = job["result"]["tests"][3];
  EXPECT_EQ(timed["run"], true);
  EXPECT_EQ(timed["samples"], 20);
  EXPECT_NEAR(timed["mean_ms"].get<double>(), 19.5, 1e-9);
  EXPECT_GT(timed["p95_ms"].get<double>(), 27.0);
  EXPECT_LE(timed["p95_ms"].get<double>(), 29.0);
  EXPECT_EQ(timed["pass"], true);  // p95 under a frame period + 25 ms
  // A file of an older version has no server part: none is told.
  EXPECT_FALSE(timed.contains("server_p95_ms")) << timed.dump();
  bool names_calibration = false;
  for (const auto& input : job["card"]["inputs"])
    names_calibration = names_calibration || input["role"] == "calibration";
  EXPECT_TRUE(names_calibration) << job["card"].dump();
}

}  // namespace
}  // namespace station::server::setup
