// Tests of the tracking thread: poses come out in order from frames pushed
// from other threads, the queue is bounded, Stop drains.
#include "server/tracking/tracking_pipeline.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <mutex>
#include <random>
#include <thread>

#include "core/io/clock.h"
#include "tests/support/synthetic_rig.h"

namespace station::server::tracking {
namespace {

TEST(TrackingPipeline, PosesFollowPushedFramesInOrder) {
  const auto rig = testing::MakeRig(testing::ServerRigOptions());
  std::mutex m;
  std::vector<core::PoseMessage> poses;
  TrackingPipelineOptions options;
  options.sync.fps = 100;
  options.estimator.filter = false;
  TrackingPipeline pipeline(rig.cameras, rig.tool, options,
                            [&](core::PoseMessage p, const FrameSet& set) {
                              EXPECT_GT(set.last_receipt_us, 0);
                              std::lock_guard lock(m);
                              poses.push_back(std::move(p));
                            });
  pipeline.Start();
  pipeline.CameraConnected(0);
  pipeline.CameraConnected(1);
  std::mt19937 rng(8);
  for (int i = 0; i < 50; ++i) {
    const auto truth = testing::ScriptedProbePose(rig, i * 0.01);
    for (size_t c = 0; c < 2; ++c) {
      TimedFrame f{c, testing::ObserveFrame(rig, c, truth, i, i * 10000, 0.0, rng),
                   core::SteadyNowUs()};
      EXPECT_TRUE(pipeline.Push(std::move(f)));
    }
  }
  pipeline.Stop();
  ASSERT_EQ(poses.size(), 50u);
  for (size_t i = 0; i < poses.size(); ++i) {
    EXPECT_TRUE(poses[i].visible);
    EXPECT_EQ(poses[i].t_us, static_cast<int64_t>(i) * 10000);
  }
  EXPECT_EQ(pipeline.stats().frames_in, 100);
  EXPECT_EQ(pipeline.stats().poses_visible, 50);
}

// Set-up: a pipeline started without a calibration ignores every frame; a
// calibration put in force later (cameras in other slots, e.g. the agents
// connected in another order) poses the tool from the next frames on, and
// the first frames after the swap are posed exactly.
TEST(TrackingPipeline, ACalibrationPutInForceLaterTracksWithoutARestart) {
  const auto rig = testing::MakeRig(testing::ServerRigOptions());
  std::mutex m;
  std::vector<core::PoseMessage> poses;
  TrackingPipelineOptions options;
  options.sync.fps = 100;
  options.estimator.filter = false;
  TrackingPipeline pipeline({}, rig.tool, options, [&](core::PoseMessage p, const FrameSet&) {
    std::lock_guard lock(m);
    poses.push_back(std::move(p));
  });
  pipeline.Start();
  // Slot 0 is the rig's camera 1 and slot 1 its camera 0.
  pipeline.CameraConnected(0);
  pipeline.CameraConnected(1);
  std::mt19937 rng(9);
  auto push = [&](int i) {
    const auto truth = testing::ScriptedProbePose(rig, i * 0.01);
    for (size_t slot = 0; slot < 2; ++slot) {
      const size_t camera = 1 - slot;
      pipeline.PushWaiting(
          TimedFrame{slot, testing::ObserveFrame(rig, camera, truth, i, i * 10000, 0.0, rng),
                     core::SteadyNowUs()});
    }
    return truth;
  };
  for (int i = 0; i < 10; ++i) push(i);
  pipeline.Flush();
  pipeline.SetCalibration({rig.cameras[1], rig.cameras[0]}, {0, 1}, options.estimator);
  std::vector<core::RigidTransform> truths;
  for (int i = 10; i < 30; ++i) truths.push_back(push(i));
  pipeline.Stop();
  EXPECT_EQ(pipeline.stats().frames_uncalibrated, 20);
  EXPECT_EQ(pipeline.stats().calibrations, 2);
  ASSERT_EQ(poses.size(), 20u);
  for (size_t i = 0; i < poses.size(); ++i) {
    ASSERT_TRUE(poses[i].visible) << i << ": " << poses[i].reason;
    EXPECT_LT((poses[i].tip - truths[i] * rig.tool.tip_in_tool).norm(), 1e-6);
  }
}

TEST(TrackingPipeline, DropsTheOldestFrameWhenTheQueueIsFull) {
  const auto rig = testing::MakeRig(testing::ServerRigOptions());
  TrackingPipelineOptions options;
  options.queue_capacity = 8;
  TrackingPipeline pipeline(rig.cameras, rig.tool, options,
                            [](core::PoseMessage, const FrameSet&) {});
  // Not started: nothing drains the queue.
  int refused = 0;
  for (int i = 0; i < 20; ++i) {
    TimedFrame f;
    f.frame.t_us = i * 1000;
    if (!pipeline.Push(f)) ++refused;
  }
  EXPECT_EQ(refused, 12);
  EXPECT_EQ(pipeline.stats().frames_dropped, 12);
}

// Waits (up to 20 s) until the pipeline has put out `n` poses.
bool WaitForPoses(const TrackingPipeline& pipeline, int64_t n) {
  for (int i = 0; i < 2000 && pipeline.stats().poses_out < n; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  return pipeline.stats().poses_out >= n;
}

// The drift watch on the tracking thread: a camera bumped by 1 degree after
// calibration is flagged, and only it; the sink hears it once; a tap gets
// every set with its frames named; a calibration put in force starts the
// watch afresh, which clears the flag (and the sink hears that too).
TEST(TrackingPipeline, WatchesDriftAndOffersFrameSetsToTaps) {
  const auto rig = testing::MakeRig(testing::ServerRigOptions(3));
  const auto bumped = testing::BumpedCamera(rig, 2, 1.0);
  std::mutex m;
  std::vector<std::pair<std::string, bool>> changes;
  TrackingPipelineOptions options;
  options.sync.fps = 30;
  options.estimator.filter = false;
  TrackingPipeline pipeline(rig.cameras, rig.tool, options,
                            [](core::PoseMessage, const FrameSet&) {});
  pipeline.SetDriftSink(
      [&](const std::vector<CameraDrift>& state, const std::vector<size_t>& changed) {
        std::lock_guard lock(m);
        for (size_t i : changed) changes.emplace_back(state[i].name, state[i].drifting);
      });
  auto tap = std::make_shared<FrameSetTap>(1000);
  pipeline.AddTap(tap);
  pipeline.Start();
  for (size_t c = 0; c < 3; ++c) pipeline.CameraConnected(c);
  std::mt19937 rng(5);
  auto push = [&](int i) {  // the world after the bump, 30 sets a second
    const auto pose = testing::ScriptedProbePose(rig, i / 30.0);
    for (size_t c = 0; c < 3; ++c) {
      TimedFrame f{c, testing::ObserveFrame(bumped, c, pose, i, i * 33'333, 0.5, rng),
                   core::SteadyNowUs()};
      f.frame.camera.clear();  // the tap's names come from the pipeline
      pipeline.PushWaiting(std::move(f));
    }
  };
  for (int i = 0; i < 240; ++i) push(i);  // 8 s
  pipeline.Flush();
  ASSERT_TRUE(WaitForPoses(pipeline, 240));
  auto drift = pipeline.drift();
  ASSERT_EQ(drift.size(), 3u);
  EXPECT_FALSE(drift[0].drifting);
  EXPECT_FALSE(drift[1].drifting);
  EXPECT_TRUE(drift[2].drifting);
  EXPECT_GT(drift[2].live_rms_px, 5.0);  // ~20 px: far over the 1.5 px threshold
  EXPECT_LT(drift[0].live_rms_px, drift[0].threshold_px);
  {
    std::lock_guard lock(m);
    ASSERT_EQ(changes.size(), 1u);
    EXPECT_EQ(changes[0], std::make_pair(rig.cameras[2].name(), true));
  }
  const auto sets = tap->Take(std::chrono::milliseconds(0));
  ASSERT_EQ(sets.size(), 240u);
  for (const auto& f : sets.back().frames)
    EXPECT_EQ(f.frame.camera, rig.cameras[f.camera_index].name());

  pipeline.RemoveTap(tap.get());
  pipeline.SetCalibration(rig.cameras, {0, 1, 2}, options.estimator);
  for (int i = 240; i < 250; ++i) push(i);
  pipeline.Flush();
  ASSERT_TRUE(WaitForPoses(pipeline, 250));
  drift = pipeline.drift();
  EXPECT_FALSE(drift[2].drifting);  // 10 sets: too few samples to flag again
  {
    std::lock_guard lock(m);
    ASSERT_EQ(changes.size(), 2u);
    EXPECT_EQ(changes[1], std::make_pair(rig.cameras[2].name(), false));
  }
  EXPECT_TRUE(tap->Take(std::chrono::milliseconds(0)).empty());
  pipeline.Stop();
}

}  // namespace
}  // namespace station::server::tracking
