// CaptureService with synthetic frames fed through OnFrame: the recording
// round-trips through core::LoadFrameRecording, counts match what was fed,
// duration and byte bounds stop it, the index survives a restart (and a
// crash), live progress is sent, stills are checked and numbered.
#include "server/setup/capture_service.h"

#include <gtest/gtest.h>

#include <chrono>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <thread>

#include "core/io/file_io.h"
#include "tests/support/synthetic_rig.h"
#include "tests/support/temp_dir.h"

namespace station::server::setup {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using station::testing::MakeRig;
using station::testing::RigCalibration;
using station::testing::ServerRigOptions;
using station::testing::WandRecording;

constexpr int64_t kT0 = 5'000'000'000;  // steady clock of the tests, us

std::string Png(int width, int height) {
  cv::Mat image(height, width, CV_8UC3, cv::Scalar(40, 80, 120));
  std::vector<uchar> out;
  cv::imencode(".png", image, out);
  return std::string(out.begin(), out.end());
}
std::string Jpeg(int width, int height) {
  cv::Mat image(height, width, CV_8UC3, cv::Scalar(40, 80, 120));
  std::vector<uchar> out;
  cv::imencode(".jpg", image, out);
  return std::string(out.begin(), out.end());
}

CaptureRequest Request(CaptureKind kind, std::optional<double> max_s = std::nullopt,
                       std::string label = "") {
  CaptureRequest r;
  r.kind = kind;
  r.max_duration_s = max_s;
  r.label = std::move(label);
  return r;
}

class CaptureServiceTest : public ::testing::Test {
 protected:
  CaptureServiceTest() : dir_(station::testing::MakeTempDir("capture_service")) {
    options_.data_dir = dir_;
    options_.progress_period_ms = 50;
    options_.agent_token = "agent-secret";
  }
  ~CaptureServiceTest() override {
    service_.reset();
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }

  CaptureHooks Hooks() {
    CaptureHooks h;
    h.calibration = [this]() -> std::optional<core::Calibration> { return calibration_; };
    h.image_size = [this](const std::string& camera) -> std::optional<std::pair<int, int>> {
      for (const auto& c : rig_.cameras)
        if (c.name() == camera) return std::pair{c.width(), c.height()};
      if (camera == "small") return std::pair{64, 48};
      return std::nullopt;
    };
    h.send_to_agent = [this](const std::string& camera, std::string text) -> core::Status {
      std::lock_guard<std::mutex> lock(mu_);
      sent_.emplace_back(camera, std::move(text));
      return core::OkStatus();
    };
    h.broadcast = [this](std::string text) {
      std::lock_guard<std::mutex> lock(mu_);
      broadcasts_.push_back(json::parse(text));
    };
    h.steady_now_us = [this] { return now_us_.load(); };
    h.system_now_us = [] { return int64_t{1'797'503'112} * 1'000'000; };  // 2026-12-17 10:25:12
    return h;
  }
  CaptureService& Open() {
    service_ = std::make_unique<CaptureService>(options_, Hooks());
    auto st = service_->Open();
    EXPECT_TRUE(st.ok()) << st.error().message;
    return *service_;
  }
  std::string StartWand(std::optional<double> max_s = std::nullopt) {
    auto started = service_->Start(Request(CaptureKind::kWand, max_s));
    EXPECT_TRUE(started.ok()) << started.error().message;
    return started.ok() ? (*started)["id"].get<std::string>() : "";
  }
  // Feeds the frames as the I/O threads would, received as they are captured.
  void Feed(const std::vector<core::FrameMessage>& frames) {
    for (const auto& f : frames) service_->OnFrame(f.camera, f, kT0 + (f.t_us - 1'000'000));
  }
  std::vector<json> Broadcasts() {
    std::lock_guard<std::mutex> lock(mu_);
    return broadcasts_;
  }

  fs::path dir_;
  CaptureServiceOptions options_;
  station::testing::Rig rig_ = MakeRig(ServerRigOptions(2));
  std::optional<core::Calibration> calibration_;
  std::atomic<int64_t> now_us_{kT0};
  std::mutex mu_;
  std::vector<std::pair<std::string, std::string>> sent_;
  std::vector<json> broadcasts_;
  std::unique_ptr<CaptureService> service_;
};

TEST_F(CaptureServiceTest, RecordsFramesExactlyAsEncodedAndCountsThem) {
  Open();
  calibration_ = RigCalibration(rig_);
  const std::string id = StartWand();
  EXPECT_EQ(id, "wand-20261217-102512");
  const auto frames = WandRecording(rig_.cameras, 250.0, 200, 0.3, 11);
  Feed(frames);
  auto stopped = service_->Stop(id);
  ASSERT_TRUE(stopped.ok()) << stopped.error().message;
  const json& c = *stopped;
  EXPECT_EQ(c["state"], "stopped");
  EXPECT_EQ(c["stop_reason"], "requested");
  EXPECT_EQ(c["frames"], frames.size());
  EXPECT_EQ(c["path"], "captures/" + id + ".jsonl");

  const fs::path path = dir_ / "captures" / (id + ".jsonl");
  EXPECT_EQ(c["bytes"], fs::file_size(path));
  EXPECT_FALSE(fs::exists(dir_ / "captures" / (id + ".jsonl.part")));
  auto loaded = core::LoadFrameRecording(path);
  ASSERT_TRUE(loaded.ok()) << loaded.error().message;
  ASSERT_EQ(loaded->size(), frames.size());
  for (size_t i = 0; i < frames.size(); ++i)
    EXPECT_EQ(core::Encode((*loaded)[i]), core::Encode(frames[i]));

  // Every instant has both ends in both cameras when they are in the image.
  int64_t left_samples = 0;
  for (const auto& f : frames) left_samples += f.camera == "left" && f.markers.size() == 2;
  EXPECT_EQ(c["cameras"]["left"]["samples"], left_samples);
  EXPECT_GT(c["samples_multi"].get<int64_t>(), 150);
  EXPECT_GT(c["cameras"]["left"]["coverage"].get<double>(), 0.3);
  // The recording spans +-200 mm about the centre: a box of at most 400 mm
  // plus half the wand each way.
  EXPECT_GT(c["volume_coverage"].get<double>(), 0.2);
  EXPECT_LE(c["volume_coverage"].get<double>(), 1.0);

  // Idempotent stop; the second start is allowed after it.
  auto again = service_->Stop(id);
  ASSERT_TRUE(again.ok());
  EXPECT_EQ((*again)["frames"], frames.size());
  EXPECT_FALSE(service_->Stop("nope").ok());
}

// The verification's wand test is waved like the wand step: its progress
// counts wand samples, not tool poses (>= 3 markers, which a wand never has).
TEST_F(CaptureServiceTest, AVerificationWandCaptureCountsWandSamples) {
  Open();
  auto started = service_->Start(Request(CaptureKind::kVerify, std::nullopt, "wand"));
  ASSERT_TRUE(started.ok()) << started.error().message;
  const std::string id = (*started)["id"].get<std::string>();
  const auto frames = WandRecording(rig_.cameras, 250.0, 100, 0.3, 4);
  Feed(frames);
  auto c = service_->Stop(id);
  ASSERT_TRUE(c.ok()) << c.error().message;
  int64_t left_samples = 0;
  for (const auto& f : frames) left_samples += f.camera == "left" && f.markers.size() == 2;
  EXPECT_GT(left_samples, 50);
  EXPECT_EQ((*c)["cameras"]["left"]["samples"], left_samples);
  EXPECT_GT((*c)["samples_multi"].get<int64_t>(), 50);
}

// Each visible pose produced while recording is timed against its capture
// instant; the latencies are written beside the recording at the stop.
TEST_F(CaptureServiceTest, KeepsTheCaptureToPoseLatencyOfPosesWhileRecording) {
  Open();
  core::PoseMessage before_start;
  before_start.visible = true;
  service_->OnPose(before_start, 1'000);  // nothing records yet: not kept
  const std::string id = StartWand();
  for (int i = 0; i < 5; ++i) {
    core::PoseMessage pose;
    pose.visible = true;
    pose.t_us = 1'000'000 + i * 33'333;
    service_->OnPose(pose, pose.t_us + 10'000 + i * 1'000);
  }
  core::PoseMessage hidden;  // a refused pose has no latency to speak of
  hidden.t_us = 2'000'000;
  service_->OnPose(hidden, 2'050'000);
  auto c = service_->Stop(id);
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ((*c)["poses"], 5);
  auto text = core::ReadTextFile(dir_ / "captures" / (id + ".latency.json"), 1 << 20);
  ASSERT_TRUE(text.ok()) << text.error().message;
  const json doc = json::parse(*text);
  EXPECT_EQ(doc["latencies_us"], json({10'000, 11'000, 12'000, 13'000, 14'000}));
  EXPECT_NE(doc["measured"].get<std::string>().find("capture instant"), std::string::npos);
  service_->OnPose(before_start, 5'000'000);  // after the stop: not kept
  EXPECT_EQ(service_->Get(id)->at("poses"), 5);
}

TEST_F(CaptureServiceTest, OneRecordingAtATime) {
  Open();
  const std::string id = StartWand();
  auto second = service_->Start(Request(CaptureKind::kFrame));
  ASSERT_FALSE(second.ok());
  EXPECT_EQ(second.error().code, core::ErrorCode::kConflict);
  EXPECT_NE(second.error().message.find(id), std::string::npos);
  ASSERT_TRUE(service_->Stop(id).ok());
  // Same second, same kind: a unique id.
  auto third = service_->Start(Request(CaptureKind::kWand));
  ASSERT_TRUE(third.ok());
  EXPECT_EQ((*third)["id"], id + "-2");
  EXPECT_FALSE(service_->Start(Request(CaptureKind::kWand, 601)).ok());
}

TEST_F(CaptureServiceTest, StopsAtTheByteBoundWithWholeLines) {
  options_.max_bytes = 8 * 1024;
  Open();
  const std::string id = StartWand();
  const auto frames = WandRecording(rig_.cameras, 250.0, 200, 0.3, 3);
  Feed(frames);
  // The writer stops itself; Stop then just reports it.
  for (int i = 0; i < 200 && service_->Get(id)->at("state") == "recording"; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  auto c = service_->Stop(id);
  ASSERT_TRUE(c.ok());
  EXPECT_EQ((*c)["stop_reason"], "max_bytes");
  const fs::path path = dir_ / "captures" / (id + ".jsonl");
  EXPECT_LE(fs::file_size(path), options_.max_bytes);
  // What fits, and not one frame more.
  size_t expected_frames = 0, bytes = 0;
  for (const auto& f : frames) {
    const size_t line = core::Encode(f).size() + 1;
    if (bytes + line > options_.max_bytes) break;
    bytes += line;
    ++expected_frames;
  }
  auto loaded = core::LoadFrameRecording(path);
  ASSERT_TRUE(loaded.ok()) << loaded.error().message;
  EXPECT_EQ(loaded->size(), expected_frames);
  EXPECT_EQ((*c)["frames"], expected_frames);
  EXPECT_EQ((*c)["bytes"], bytes);
}

TEST_F(CaptureServiceTest, StopsAtTheDurationBound) {
  Open();
  // By the frames' receipt: 1 s at 30 fps is 30 instants of 2 cameras.
  const std::string id = StartWand(1.0);
  Feed(WandRecording(rig_.cameras, 250.0, 60, 0.3, 5));
  for (int i = 0; i < 200 && service_->Get(id)->at("state") == "recording"; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  auto c = service_->Get(id);
  EXPECT_EQ((*c)["stop_reason"], "max_duration");
  // Receipts run kT0 .. kT0 + 1 s (camera 1 is 4 ms behind camera 0).
  EXPECT_EQ((*c)["frames"], 30 * 2 + 1);
  EXPECT_DOUBLE_EQ((*c)["duration_s"].get<double>(), 0.0);  // the steady clock did not move

  // By the clock, with no frames at all.
  const std::string id2 = StartWand(0.5);
  now_us_ += 600'000;
  for (int i = 0; i < 200 && service_->Get(id2)->at("state") == "recording"; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  EXPECT_EQ(service_->Get(id2)->at("stop_reason"), "max_duration");
  EXPECT_DOUBLE_EQ(service_->Get(id2)->at("duration_s").get<double>(), 0.5);
}

TEST_F(CaptureServiceTest, SendsProgressWhileRecordingAndOnceAtTheStop) {
  Open();
  const std::string id = StartWand();
  Feed(WandRecording(rig_.cameras, 250.0, 30, 0.3, 9));
  now_us_ += 100'000;  // past two progress periods
  for (int i = 0; i < 200 && Broadcasts().size() < 2; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  ASSERT_TRUE(service_->Stop(id).ok());
  const auto sent = Broadcasts();
  ASSERT_GE(sent.size(), 3u);  // start, progress, stop
  for (const auto& m : sent) {
    EXPECT_EQ(m["type"], "capture");
    EXPECT_EQ(m["id"], id);
  }
  EXPECT_EQ(sent[1]["state"], "recording");
  // The writer may have counted only part of the frames at the tick.
  EXPECT_GT(sent[1]["frames"].get<int64_t>(), 0);
  EXPECT_LE(sent[1]["frames"].get<int64_t>(), 60);
  EXPECT_EQ(sent.back()["state"], "stopped");
  EXPECT_EQ(sent.back()["frames"], 60);
  EXPECT_EQ(std::count_if(sent.begin(), sent.end(),
                          [](const json& m) { return m["state"] == "stopped"; }),
            1);
}

TEST_F(CaptureServiceTest, ListsCapturesAfterARestartNewestFirst) {
  Open();
  const std::string a = StartWand();
  Feed(WandRecording(rig_.cameras, 250.0, 20, 0.3, 1));
  ASSERT_TRUE(service_->Stop(a).ok());
  auto b = service_->Start(Request(CaptureKind::kVerify, std::nullopt, "jitter"));
  ASSERT_TRUE(b.ok());
  const json before = service_->List();
  service_.reset();  // a clean shutdown stops the recording
  Open();
  const json after = service_->List();
  ASSERT_EQ(after["captures"].size(), 2u);
  EXPECT_EQ(after["captures"][0]["id"], (*b)["id"]);
  EXPECT_EQ(after["captures"][0]["label"], "jitter");
  EXPECT_EQ(after["captures"][0]["stop_reason"], "shutdown");
  EXPECT_EQ(after["captures"][1], before["captures"][1]);
  auto info = service_->Find(a);
  ASSERT_TRUE(info.ok());
  EXPECT_FALSE(info->recording);
  EXPECT_EQ(info->recording_path, dir_ / "captures" / (a + ".jsonl"));
}

TEST_F(CaptureServiceTest, KeepsTheWholeLinesOfACaptureACrashInterrupted) {
  fs::create_directories(dir_ / "captures");
  const auto frames = WandRecording(rig_.cameras, 250.0, 3, 0.3, 1);
  {
    std::ofstream part(dir_ / "captures" / "wand-1.jsonl.part");
    for (const auto& f : frames) part << core::Encode(f) << "\n";
    part << "{\"type\":\"frame\",\"cam";  // the crash cut this line
  }
  const json index = {{"captures", {{{"id", "wand-1"}, {"kind", "wand"}, {"state", "recording"}}}}};
  ASSERT_TRUE(core::WriteFileAtomic(dir_ / "captures" / "index.json", index.dump()).ok());
  Open();
  auto c = service_->Get("wand-1");
  ASSERT_TRUE(c.ok());
  EXPECT_EQ((*c)["state"], "stopped");
  EXPECT_EQ((*c)["stop_reason"], "interrupted");
  EXPECT_EQ((*c)["frames"], frames.size());
  EXPECT_EQ((*c)["cameras"]["left"]["frames"], 3);
  auto loaded = core::LoadFrameRecording(dir_ / "captures" / "wand-1.jsonl");
  ASSERT_TRUE(loaded.ok()) << loaded.error().message;
  EXPECT_EQ(loaded->size(), frames.size());
}

TEST_F(CaptureServiceTest, AsksTheAgentForAStill) {
  Open();
  auto board = service_->Start(Request(CaptureKind::kBoard));
  ASSERT_TRUE(board.ok());
  const std::string id = (*board)["id"];
  auto upload = service_->RequestStill(id, "left");
  ASSERT_TRUE(upload.ok()) << upload.error().message;
  EXPECT_EQ(*upload, "/api/captures/" + id + "/stills/left");
  ASSERT_EQ(sent_.size(), 1u);
  EXPECT_EQ(sent_[0].first, "left");
  EXPECT_EQ(json::parse(sent_[0].second),
            (json{{"type", "still"}, {"capture", id}, {"upload", *upload}}));
  EXPECT_EQ(service_->RequestStill(id, "nobody").error().code, core::ErrorCode::kNotFound);
  EXPECT_EQ(service_->RequestStill("nope", "left").error().code, core::ErrorCode::kNotFound);
  ASSERT_TRUE(service_->Stop(id).ok());
  const std::string wand = StartWand();
  EXPECT_EQ(service_->RequestStill(wand, "left").error().code, core::ErrorCode::kInvalidArgument);
}

TEST_F(CaptureServiceTest, SavesCheckedStillsAtomicallyAndNumbersThem) {
  Open();
  auto board = service_->Start(Request(CaptureKind::kBoard));
  const std::string id = (*board)["id"];
  const std::string png = Png(64, 48);
  auto first = service_->SaveStill(id, "small", "image/png", png);
  ASSERT_TRUE(first.ok()) << first.error().message;
  EXPECT_EQ(*first, "small-0001.png");
  auto second = service_->SaveStill(id, "small", "image/jpeg; charset=binary", Jpeg(64, 48));
  ASSERT_TRUE(second.ok()) << second.error().message;
  EXPECT_EQ(*second, "small-0002.jpg");
  const fs::path folder = dir_ / "captures" / id;
  EXPECT_EQ(*core::ReadTextFile(folder / "small-0001.png"), png);

  // Refused, and nothing written: wrong type, magic, undecodable, size, camera.
  EXPECT_FALSE(service_->SaveStill(id, "small", "text/plain", png).ok());
  EXPECT_FALSE(service_->SaveStill(id, "small", "image/jpeg", png).ok());
  std::string broken = png.substr(0, 40);
  EXPECT_EQ(service_->SaveStill(id, "small", "image/png", broken).error().code,
            core::ErrorCode::kInvalidArgument);
  auto wrong_size = service_->SaveStill(id, "small", "image/png", Png(32, 24));
  ASSERT_FALSE(wrong_size.ok());
  EXPECT_NE(wrong_size.error().message.find("64x48"), std::string::npos);
  EXPECT_EQ(service_->SaveStill(id, "nobody", "image/png", png).error().code,
            core::ErrorCode::kNotFound);
  EXPECT_EQ(service_->SaveStill(id, "../x", "image/png", png).error().code,
            core::ErrorCode::kNotFound);
  EXPECT_EQ(service_->SaveStill("nope", "small", "image/png", png).error().code,
            core::ErrorCode::kNotFound);
  size_t files = 0;
  for (const auto& e : fs::directory_iterator(folder)) files += e.is_regular_file();
  EXPECT_EQ(files, 2u);  // no temp file left over

  auto c = service_->Get(id);
  EXPECT_EQ((*c)["stills"]["small"], (json{"small-0001.png", "small-0002.jpg"}));
  EXPECT_EQ((*c)["cameras"]["small"]["samples"], 2);
  auto info = service_->Find(id);
  ASSERT_EQ(info->stills["small"].size(), 2u);
  EXPECT_EQ(info->stills["small"][0], folder / "small-0001.png");
}

TEST_F(CaptureServiceTest, ParsesRequests) {
  auto ok = ParseCaptureRequest(
      json{{"kind", "wand"}, {"max_duration_s", 30}, {"ids", {3, 4}}, {"label", "x"}});
  ASSERT_TRUE(ok.ok()) << ok.error().message;
  EXPECT_EQ(ok->ids, (std::vector<int>{3, 4}));
  EXPECT_EQ(*ok->max_duration_s, 30.0);
  for (const json& bad :
       {json{{"kind", "magic"}}, json::object(), json{{"kind", "wand"}, {"ids", {1}}},
        json{{"kind", "wand"}, {"max_duration_s", -1}}, json{{"kind", "frame"}, {"ids", "1"}},
        json{{"kind", "frame"}, {"label", std::string(65, 'x')}},
        json{{"kind", "frame"}, {"label", "a\nb"}}}) {
    EXPECT_FALSE(ParseCaptureRequest(bad).ok()) << bad.dump();
  }
}

}  // namespace
}  // namespace station::server::setup
