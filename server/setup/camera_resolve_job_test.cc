// Tests of the live re-solve of one camera's pose as a calibration job: a
// synthetic pipeline offers frame sets of a rig whose camera 2 was bumped
// after calibration to the job's tap; the job's result restores the
// camera's pose, accept puts it in force and keeps it in the history,
// rollback goes back.
#include "server/setup/camera_resolve_job.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <atomic>
#include <optional>
#include <random>
#include <thread>

#include "server/setup/calibration_test_util.h"
#include "server/tracking/pose_gates.h"

namespace station::server::setup {
namespace {

using nlohmann::json;

// The tracking pipeline's side: while a tap is open, frame sets of `truth`
// (random tool poses, 0.5 px centroid noise) are offered to it, ~500 a
// second. `see_tool = false`: the tool is out of every camera's view.
class SyntheticLive {
 public:
  explicit SyntheticLive(station::testing::Rig truth) : truth_(std::move(truth)) {}
  ~SyntheticLive() { Close(); }

  LiveTracking Hooks(std::function<core::Calibration()> in_force) {
    return LiveTracking{
        .open_tap = [this] { return Open(); },
        .close_tap = [this](const tracking::FrameSetTap*) { Close(); },
        .gates =
            [](const core::Calibration& c) { return tracking::GatesForCalibration(c.cameras, {}); },
        .calibration_in_force = std::move(in_force)};
  }
  void SetTruth(station::testing::Rig truth) {
    std::lock_guard lock(mutex_);
    truth_ = std::move(truth);
  }
  std::atomic<bool> see_tool{true};
  std::atomic<double> noise_px{0.5};  // centroid noise SD
  std::atomic<int> opened{0};
  std::atomic<int> closed{0};

 private:
  std::shared_ptr<tracking::FrameSetTap> Open() {
    Close();
    auto tap = std::make_shared<tracking::FrameSetTap>();
    running_ = true;
    ++opened;
    feeder_ = std::thread([this, tap] {
      std::mt19937 rng(11);
      for (int64_t i = 0; running_; ++i) {
        tracking::FrameSet set;
        set.t_us = i * 2000;
        {
          std::lock_guard lock(mutex_);
          const auto pose = station::testing::RandomToolPose(truth_, rng);
          for (size_t c = 0; c < truth_.cameras.size(); ++c) {
            tracking::TimedFrame f{
                c, station::testing::ObserveFrame(truth_, c, pose, i, set.t_us, noise_px, rng), 0};
            if (!see_tool) f.frame.markers.clear();
            set.frames.push_back(std::move(f));
          }
        }
        tap->Offer(std::move(set));
        std::this_thread::sleep_for(std::chrono::milliseconds(2));
      }
    });
    return tap;
  }
  void Close() {
    if (!feeder_.joinable()) return;
    running_ = false;
    feeder_.join();
    ++closed;
  }

  std::mutex mutex_;
  station::testing::Rig truth_;
  std::atomic<bool> running_{false};
  std::thread feeder_;
};

double RotationErrorDeg(const core::Camera& a, const core::Camera& b) {
  const Eigen::Matrix3d d =
      a.camera_from_world().rotation * b.camera_from_world().rotation.transpose();
  return Eigen::AngleAxisd(d).angle() * 180.0 / M_PI;
}

class CameraResolveJobTest : public testing::ServiceFixture {
 protected:
  CameraResolveJobTest()
      : rig3_(station::testing::MakeRig(station::testing::ServerRigOptions(3))),
        bumped_(station::testing::BumpedCamera(rig3_, 2, 1.0)),
        live_(bumped_) {
    for (auto& c : rig3_.cameras) c.set_rms_px(0.3);
    in_force_.cameras = rig3_.cameras;
  }
  ~CameraResolveJobTest() override { service_.reset(); }
  CalibrationServiceOptions LiveOptions() {
    CalibrationServiceOptions o = Options();
    o.live = live_.Hooks(o.calibration_in_force);
    return o;
  }
  CalibrationService& LiveService() {
    if (!service_) service_ = std::move(CalibrationService::Create(LiveOptions())).value();
    return *service_;
  }
  json Run(const json& request) {
    auto job = LiveService().Solve(request);
    STATION_CHECK(job.ok(), job.ok() ? "" : job.error().message);
    LiveService().WaitIdle();
    return *LiveService().Job(*job);
  }
  std::string Bumped() const { return rig3_.cameras[2].name(); }

  station::testing::Rig rig3_;
  station::testing::Rig bumped_;
  SyntheticLive live_;
};

TEST_F(CameraResolveJobTest, ReSolvesTheBumpedCameraAndAcceptPutsItInForce) {
  const json job = Run({{"kind", "camera"}, {"camera", Bumped()}, {"seconds", 3}});
  ASSERT_EQ(job["state"], "done") << job.dump();
  EXPECT_EQ(live_.opened, 1);
  EXPECT_EQ(live_.closed, 1);  // the tap is off once the job ends
  const json& r = job["result"];
  std::printf("re-solve of a 1 deg bump: %d sightings, %.2f -> %.2f px, turned %.3f deg\n",
              r["sightings"].get<int>(), r["rms_before_px"].get<double>(),
              r["rms_after_px"].get<double>(), r["rotation_change_deg"].get<double>());
  EXPECT_GE(r["sightings"].get<int>(), 100);
  EXPECT_GT(r["rms_before_px"].get<double>(), 10.0);
  // 0.5 px centroid noise (~0.7 px in 2-D) plus the error of the poses the
  // other cameras give.
  EXPECT_LT(r["rms_after_px"].get<double>(), 1.5);
  EXPECT_NEAR(r["rotation_change_deg"].get<double>(), 1.0, 0.1);
  EXPECT_EQ(job["card"]["command"], "camera");
  EXPECT_TRUE(job["card"]["pass"].get<bool>());
  EXPECT_FALSE(job["progress"].empty());

  auto entry = LiveService().Accept(job["job"]);
  ASSERT_TRUE(entry.ok()) << entry.error().message;
  EXPECT_EQ(entry->kind, "camera");
  const core::Calibration now = InForce();
  ASSERT_EQ(now.cameras.size(), 3u);
  EXPECT_LT(RotationErrorDeg(now.cameras[2], bumped_.cameras[2]), 0.1);
  EXPECT_LT((now.cameras[2].CentreInWorld() - bumped_.cameras[2].CentreInWorld()).norm(), 5.0);
  for (size_t c = 0; c < 2; ++c) {  // the others stay as they were
    EXPECT_LT(RotationErrorDeg(now.cameras[c], rig3_.cameras[c]), 1e-9);
    EXPECT_LT((now.cameras[c].CentreInWorld() - rig3_.cameras[c].CentreInWorld()).norm(), 1e-9);
  }
  EXPECT_EQ(LiveService().History()["current"], entry->id);

  // Bumped again (2 deg): a second re-solve, accepted; rollback restores the first.
  live_.SetTruth(station::testing::BumpedCamera(rig3_, 2, 2.0));
  const json second = Run({{"kind", "camera"}, {"camera", Bumped()}, {"seconds", 2}});
  ASSERT_EQ(second["state"], "done") << second.dump();
  EXPECT_NEAR(second["result"]["rotation_change_deg"].get<double>(), 1.0, 0.15);
  ASSERT_TRUE(LiveService().Accept(second["job"]).ok());
  EXPECT_GT(RotationErrorDeg(InForce().cameras[2], bumped_.cameras[2]), 0.5);
  ASSERT_TRUE(LiveService().Rollback(entry->id).ok());
  EXPECT_LT(RotationErrorDeg(InForce().cameras[2], bumped_.cameras[2]), 0.1);
  EXPECT_EQ(LiveService().History()["current"], entry->id);
}

// Two re-solves done, the second accepted: the first was made from the
// calibration the second replaced, so accepting it is a conflict that keeps
// the second in force.
TEST_F(CameraResolveJobTest, AResultSolvedOnAReplacedCalibrationIsRefused) {
  const json first = Run({{"kind", "camera"}, {"camera", Bumped()}, {"seconds", 1}});
  ASSERT_EQ(first["state"], "done") << first.dump();
  const json second = Run({{"kind", "camera"}, {"camera", Bumped()}, {"seconds", 1}});
  ASSERT_EQ(second["state"], "done") << second.dump();
  auto accepted = LiveService().Accept(second["job"]);
  ASSERT_TRUE(accepted.ok()) << accepted.error().message;
  const std::string in_force = core::EncodeCalibration(InForce());

  auto stale = LiveService().Accept(first["job"]);
  ASSERT_FALSE(stale.ok());
  EXPECT_EQ(stale.error().code, core::ErrorCode::kConflict);
  EXPECT_NE(stale.error().message.find("no longer in force"), std::string::npos)
      << stale.error().message;
  // It names the newer calibration, the one in force.
  EXPECT_NE(stale.error().message.find("calibration " + accepted->id + " (camera, made "),
            std::string::npos)
      << stale.error().message;
  EXPECT_EQ(core::EncodeCalibration(InForce()), in_force);
  EXPECT_EQ(LiveService().History()["current"], accepted->id);
  EXPECT_EQ(LiveService().History()["entries"].size(), 1u);
  // Accepting the one in force again still answers its entry.
  EXPECT_EQ(LiveService().Accept(second["job"])->id, accepted->id);
}

// A 2-camera rig: the other camera alone poses the tool (camera_resolve_pair.h).
// With 0.5 px blobs the re-solve meets the card's threshold (1.8 px for a
// 0.3 px calibration); with 3 px blobs it cannot, and the job refuses with
// a message saying why and what to do, offering nothing to accept.
TEST_F(CameraResolveJobTest, TwoCameraReSolveThatCannotMeetTheThresholdIsRefused) {
  station::testing::Rig rig2 = station::testing::MakeRig(station::testing::ServerRigOptions(2));
  for (auto& c : rig2.cameras) c.set_rms_px(0.3);
  {
    std::lock_guard lock(mutex_);
    in_force_.cameras = rig2.cameras;
  }
  live_.SetTruth(station::testing::BumpedCamera(rig2, 1, 1.0));
  const json request = {{"kind", "camera"}, {"camera", rig2.cameras[1].name()}, {"seconds", 2}};
  const json clean = Run(request);
  ASSERT_EQ(clean["state"], "done") << clean.dump();
  EXPECT_LT(clean["result"]["rms_after_px"].get<double>(),
            clean["result"]["threshold_px"].get<double>());

  live_.noise_px = 3.0;
  const std::string in_force = core::EncodeCalibration(InForce());
  const json noisy = Run(request);
  ASSERT_EQ(noisy["state"], "failed") << noisy.dump();
  const std::string error = noisy["error"].get<std::string>();
  std::printf("2-camera re-solve with 3 px blobs: %s\n", error.c_str());
  EXPECT_NE(error.find("camera '" + rig2.cameras[1].name() +
                       "': re-solved from the other camera's view alone"),
            std::string::npos)
      << error;
  EXPECT_NE(error.find("px RMS, over the threshold of 1.80 px"), std::string::npos) << error;
  EXPECT_NE(error.find("show the tool's markers to both cameras at once"), std::string::npos)
      << error;
  EXPECT_FALSE(LiveService().Accept(noisy["job"]).ok());
  EXPECT_EQ(core::EncodeCalibration(InForce()), in_force);
  EXPECT_EQ(LiveService().History()["entries"].size(), 0u);
}

TEST_F(CameraResolveJobTest, RefusesWhatCannotBeReSolved) {
  auto code = [&](const json& request) -> std::optional<core::ErrorCode> {
    auto job = LiveService().Solve(request);
    if (job.ok()) return std::nullopt;
    return job.error().code;
  };
  EXPECT_EQ(code({{"kind", "camera"}, {"camera", "nosuch"}}), core::ErrorCode::kNotFound);
  EXPECT_EQ(code({{"kind", "camera"}}), core::ErrorCode::kInvalidArgument);
  EXPECT_EQ(code({{"kind", "camera"}, {"camera", Bumped()}, {"seconds", 0}}),
            core::ErrorCode::kInvalidArgument);
  EXPECT_EQ(code({{"kind", "camera"}, {"camera", Bumped()}, {"secs", 2}}),
            core::ErrorCode::kInvalidArgument);
  {
    std::lock_guard lock(mutex_);
    // One camera: nothing to pose the tool with (two re-solve through the
    // other's monocular poses: camera_resolve_pair.h).
    in_force_.cameras.resize(1);
  }
  auto one = LiveService().Solve({{"kind", "camera"}, {"camera", rig3_.cameras[0].name()}});
  ASSERT_FALSE(one.ok());
  EXPECT_NE(one.error().message.find("needs another calibrated camera"), std::string::npos)
      << one.error().message;
  EXPECT_EQ(live_.opened, 0);
  // Without live tracking (the hook unset) the kind is unavailable.
  auto plain = std::move(CalibrationService::Create(Options())).value();
  EXPECT_EQ(plain->Solve({{"kind", "camera"}, {"camera", "x"}}).error().code,
            core::ErrorCode::kUnavailable);
}

TEST_F(CameraResolveJobTest, FailsClearlyWhenTheToolIsNotSeenAndStopsOnCancel) {
  live_.see_tool = false;
  const json job = Run({{"kind", "camera"}, {"camera", Bumped()}, {"seconds", 1}});
  EXPECT_EQ(job["state"], "failed");
  EXPECT_NE(job["error"].get<std::string>().find("wave the tool in view of this camera"),
            std::string::npos)
      << job["error"];
  EXPECT_EQ(LiveService().History()["entries"].size(), 0u);

  live_.see_tool = true;
  auto id = LiveService().Solve({{"kind", "camera"}, {"camera", Bumped()}, {"seconds", 60}});
  ASSERT_TRUE(id.ok());
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  ASSERT_TRUE(LiveService().Cancel(*id).ok());
  LiveService().WaitIdle();
  EXPECT_EQ((*LiveService().Job(*id))["state"], "cancelled");
  EXPECT_EQ(live_.opened.load(), live_.closed.load());
}

}  // namespace
}  // namespace station::server::setup
