// The V4L2 capture path against a simulated UVC webcam under it
// (fake_v4l2_camera.h): format choice, locked controls, buffer timestamps,
// decoded frames scored against the scene's ground truth.
#include "pi-agent/capture/v4l2_source.h"

#include <gtest/gtest.h>
#include <linux/videodev2.h>

#include <cstdio>

#include "core/io/clock.h"
#include "pi-agent/capture/capture_test_support.h"
#include "pi-agent/capture/fake_v4l2_camera.h"
#include "pi-agent/capture/sensor_clock.h"

namespace station::agent {
namespace {

using testing::FakeCameraModel;
using testing::FakeCameraState;
using testing::FakeV4l2Camera;

// A typical USB webcam: MJPEG up to 30 fps, YUYV at 640x480 only at
// `yuyv_fps` (USB 2 bandwidth).
FakeCameraModel Webcam(const std::string& gt, double yuyv_fps = 10) {
  FakeCameraModel m;
  m.modes = {{V4L2_PIX_FMT_MJPEG, 640, 480, 30},
             {V4L2_PIX_FMT_MJPEG, 320, 240, 30},
             {V4L2_PIX_FMT_YUYV, 640, 480, yuyv_fps},
             {V4L2_PIX_FMT_YUYV, 320, 240, 30}};
  m.gt_path = gt;
  return m;
}

struct Opened {
  std::unique_ptr<V4l2FrameSource> source;
  std::shared_ptr<FakeCameraState> state;
};

Opened Open(const std::string& spec, FakeCameraModel model) {
  auto parsed = ParseV4l2Spec(spec, {});
  EXPECT_TRUE(parsed.ok()) << parsed.error().message;
  Opened o;
  o.state = std::make_shared<FakeCameraState>();
  auto source =
      V4l2FrameSource::Open(*parsed, std::make_unique<FakeV4l2Camera>(std::move(model), o.state));
  EXPECT_TRUE(source.ok()) << source.error().message;
  if (source.ok()) o.source = std::move(*source);
  return o;
}

// Reads n frames, checking each stamp against the camera's; then closes
// the source (the scene writes its ground truth) and scores the frames.
testing::MarkerScore ReadAndScore(Opened& o, const std::string& gt, const MarkerConfig& config,
                                  int n) {
  std::vector<std::pair<size_t, cv::Mat>> frames;
  for (int i = 0; i < n; ++i) {
    auto frame = o.source->Next();
    EXPECT_TRUE(frame.ok()) << frame.error().message;
    if (!frame.ok() || !frame->has_value()) break;
    // The frame just dequeued is the camera's newest.
    const size_t seq = o.state->stamps_ns.size() - 1;
    const int64_t truth_us =
        KernelClockToSteadyUs(o.state->stamps_ns[seq], KernelClock::kMonotonic);
    EXPECT_NEAR(static_cast<double>((*frame)->capture_us), static_cast<double>(truth_us), 5.0);
    // Stamped at exposure (30 ms before the buffer was handed out), not arrival.
    EXPECT_GE(core::SteadyNowUs() - (*frame)->capture_us, 30000);
    frames.emplace_back(seq, (*frame)->bgr);
  }
  o.source.reset();
  Segmenter segmenter(config);
  testing::MarkerScore score;
  const auto truth = testing::ReadJsonLines(gt);
  for (const auto& [seq, bgr] : frames)
    testing::ScoreFrame(segmenter.Segment(bgr), truth.at(seq), &score);
  std::printf("frames %zu: found %d of %d fully visible markers, max error %.3f px\n",
              frames.size(), score.found, score.truth, score.max_error_px);
  return score;
}

TEST(V4l2FrameSource, MjpegAtTheRequestedRateWithExposureAndWhiteBalanceLocked) {
  const auto gt = (testing::TempDir("v4l2") / "gt.jsonl").string();
  // YUYV cannot do 640x480 at 30 fps here, so auto picks MJPEG.
  Opened o = Open("v4l2:/dev/video0,width=640,height=480,fps=30,settle=0.5", Webcam(gt));
  ASSERT_TRUE(o.source);
  auto& s = *o.source;
  EXPECT_EQ(s.fourcc(), V4l2FrameSource::kMjpg);
  EXPECT_TRUE(s.compressed());
  EXPECT_EQ(s.width(), 640);
  EXPECT_DOUBLE_EQ(s.fps(), 30);
  EXPECT_EQ(s.timestamp_source(), "sensor");
  // The camera's automatic loops were switched off at their settled values.
  const auto& c = o.state->controls;
  EXPECT_EQ(c.at(V4L2_CID_EXPOSURE_AUTO), V4L2_EXPOSURE_MANUAL);
  EXPECT_EQ(c.at(V4L2_CID_EXPOSURE_ABSOLUTE), testing::kSettledExposure);
  EXPECT_EQ(c.at(V4L2_CID_EXPOSURE_AUTO_PRIORITY), 0);
  EXPECT_EQ(c.at(V4L2_CID_AUTO_WHITE_BALANCE), 0);
  EXPECT_EQ(c.at(V4L2_CID_WHITE_BALANCE_TEMPERATURE), testing::kSettledWhiteBalance);
  std::map<std::string, int64_t> locked;
  for (const auto& l : s.locked()) locked[l.name] = l.value;
  EXPECT_EQ(locked["auto_exposure"], V4L2_EXPOSURE_MANUAL);
  EXPECT_EQ(locked["exposure_time_absolute"], testing::kSettledExposure);
  EXPECT_EQ(locked["white_balance_automatic"], 0);
  EXPECT_EQ(locked["white_balance_temperature"], testing::kSettledWhiteBalance);
  EXPECT_EQ(locked["gain"], testing::kGainValue);
  EXPECT_EQ(s.not_locked(), std::vector<std::string>{"focus"});
  EXPECT_NE(s.Describe().find("MJPG 640x480 @ 30.00 fps"), std::string::npos) << s.Describe();

  // MJPEG rims need the compressed-source limits (applied by the agent).
  const auto score = ReadAndScore(o, gt, ForCompressedFrames(DefaultMarkerConfig()), 8);
  EXPECT_GT(score.truth, 20);
  EXPECT_GE(score.found, score.truth * 85 / 100) << score.found << " of " << score.truth;
  // JPEG at quality 90: the video-file test's 0.5 px (docs) plus a margin
  // (the same-hue edge rule of the segmenter measures JPEG rims ~0.1 px
  // worse than before: docs/pi-agent.md).
  EXPECT_LE(score.max_error_px, 0.7);
  EXPECT_EQ(score.false_ids, 0);
  // Locked: the exposure no longer moved while the frames were read.
  EXPECT_EQ(o.state->controls.at(V4L2_CID_EXPOSURE_ABSOLUTE), testing::kSettledExposure);
}

TEST(V4l2FrameSource, YuyvWhereItReachesTheRateAndRawFramesNeedNoLooserLimits) {
  const auto gt = (testing::TempDir("v4l2") / "gt.jsonl").string();
  Opened o = Open("v4l2:/dev/video1,width=640,height=480,fps=30,settle=0.3", Webcam(gt, 30));
  ASSERT_TRUE(o.source);
  EXPECT_EQ(o.source->fourcc(), V4l2FrameSource::kYuyv);
  EXPECT_FALSE(o.source->compressed());
  const auto score = ReadAndScore(o, gt, DefaultMarkerConfig(), 8);
  EXPECT_GT(score.truth, 20);
  EXPECT_GE(score.found, score.truth * 95 / 100) << score.found << " of " << score.truth;
  EXPECT_LE(score.max_error_px, 0.3);
}

TEST(V4l2FrameSource, WithoutMonotonicBufferStampsFramesAreStampedOnArrival) {
  FakeCameraModel m = Webcam("");
  m.timestamp_flags = V4L2_BUF_FLAG_TIMESTAMP_UNKNOWN;
  m.auto_white_balance = false;
  Opened o = Open("v4l2:0,width=320,height=240,format=mjpeg,lock=off", m);
  ASSERT_TRUE(o.source);
  EXPECT_EQ(o.source->timestamp_source(), "arrival");
  // Stamped inside Next(), when the buffer is dequeued (a bound on how long
  // ago flakes on a busy machine).
  const int64_t before_us = core::SteadyNowUs();
  auto frame = o.source->Next();
  const int64_t after_us = core::SteadyNowUs();
  ASSERT_TRUE(frame.ok()) << frame.error().message;
  EXPECT_GE((*frame)->capture_us, before_us);
  EXPECT_LE((*frame)->capture_us, after_us);
  // lock=off leaves the automatic loops alone.
  EXPECT_EQ(o.state->controls.at(V4L2_CID_EXPOSURE_AUTO), V4L2_EXPOSURE_APERTURE_PRIORITY);
}

TEST(V4l2FrameSource, ErrorsNameTheProblem) {
  // A Raspberry Pi camera's unicam node: raw Bayer only.
  FakeCameraModel raw;
  raw.other_formats = {v4l2_fourcc('p', 'R', 'A', 'A'), v4l2_fourcc('R', 'G', '1', '0')};
  raw.modes = {};
  auto state = std::make_shared<FakeCameraState>();
  auto s = V4l2FrameSource::Open(*ParseV4l2Spec("/dev/video0", {}),
                                 std::make_unique<FakeV4l2Camera>(raw, state));
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().message,
            "v4l2 /dev/video0: offers neither MJPEG nor YUYV (pRAA, RG10); a Raspberry Pi "
            "camera module's raw node? use rpicam:");

  s = V4l2FrameSource::Open(
      *ParseV4l2Spec("v4l2:/dev/video0,width=1920,height=1080,format=yuyv", {}),
      std::make_unique<FakeV4l2Camera>(Webcam(""), state));
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().message,
            "v4l2 /dev/video0: width/height: 1920x1080 not offered in YUYV (the camera gave "
            "640x480)");

  EXPECT_EQ(ParseV4l2Spec("v4l2:/dev/video0,format=h264", {}).error().message,
            "v4l2: format: expected mjpeg, yuyv or auto, got 'h264'");
  EXPECT_EQ(ParseV4l2Spec("v4l2:/dev/video0,width=wide", {}).error().message,
            "v4l2: width: expected an integer in [16, 8192], got 'wide'");
  EXPECT_EQ(ParseV4l2Spec("v4l2:/dev/video0,width=640", {}).error().message,
            "v4l2: width and height: give both or neither");
  EXPECT_NE(ParseV4l2Spec("v4l2:/dev/video0,exposure=5", {})
                .error()
                .message.find("v4l2: unknown key 'exposure'"),
            std::string::npos);
  EXPECT_EQ(ParseV4l2Spec("3", {})->device, "/dev/video3");
}

}  // namespace
}  // namespace station::agent
