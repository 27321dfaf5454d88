// The rpicam-vid capture path against fake_rpicam_vid, a program writing
// rpicam-vid's streams (raw I420 on stdout, txt metadata on the FIFO).
#include "pi-agent/capture/rpicam_source.h"

#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include "core/io/clock.h"
#include "pi-agent/capture/capture_test_support.h"
#include "pi-agent/capture/sensor_clock.h"

namespace station::agent {
namespace {

using testing::ReadJsonLines;
using testing::TempDir;

// A record as rpicam-vid's write_metadata() prints it in txt format
// (output/output.cpp): "Name=ControlValue::toString()" per control.
constexpr const char* kRecord =
    "SensorTimestamp=1234567890123\n"
    "ScalerCrop=(0, 0)/4608x2592\n"
    "ExposureTime=9987\n"
    "AnalogueGain=2.133333\n"
    "DigitalGain=1.012000\n"
    "ColourGains=[ 1.812345, 1.567890 ]\n"
    "SensorBlackLevels=[ 4096, 4096, 4096, 4096 ]\n"
    "LensPosition=1.500000\n"
    "AeLocked=true\n";

TEST(RpicamMetadata, ParsesTheTxtRecordOfRpicamVid) {
  auto m = ParseRpicamMetadata(kRecord);
  ASSERT_TRUE(m.ok()) << m.error().message;
  EXPECT_EQ(*m->sensor_timestamp_ns, 1234567890123);
  EXPECT_DOUBLE_EQ(*m->exposure_us, 9987);
  EXPECT_DOUBLE_EQ(*m->analogue_gain, 2.133333);
  EXPECT_DOUBLE_EQ((*m->colour_gains)[0], 1.812345);
  EXPECT_DOUBLE_EQ((*m->colour_gains)[1], 1.567890);
  auto lock = LockFromMetadata(*m);
  ASSERT_TRUE(lock.ok()) << lock.error().message;
  EXPECT_EQ(lock->exposure_us, 9987);
  EXPECT_NEAR(lock->gain, 2.133333 * 1.012, 1e-9);  // --gain is analogue x digital
  EXPECT_DOUBLE_EQ(*lock->lens_position, 1.5);

  EXPECT_EQ(ParseRpicamMetadata("ColourGains=[ 1.8 ]\n").error().message,
            "metadata: ColourGains: expected [ red, blue ]");
  EXPECT_EQ(LockFromMetadata(*ParseRpicamMetadata("SensorTimestamp=5\n")).error().message,
            "rpicam: cannot lock exposure: the settled frame's metadata lacks ExposureTime "
            "AnalogueGain ColourGains");
}

TEST(RpicamSpec, DefaultsFromTheOptionsAndErrorsNameTheKey) {
  SourceOptions o;
  o.width = 640;
  o.height = 480;
  o.fps = 50;
  auto s = ParseRpicamSpec("rpicam:", o);
  ASSERT_TRUE(s.ok()) << s.error().message;
  EXPECT_EQ(s->width, 640);
  EXPECT_EQ(s->fps, 50);
  EXPECT_EQ(s->frame_bytes, 640 * 480 * 3 / 2);
  s = ParseRpicamSpec("libcamera:camera=1,width=1920,height=1080,fps=30,settle=0.5,lock=off", {});
  ASSERT_TRUE(s.ok()) << s.error().message;
  EXPECT_EQ(s->camera, 1);
  EXPECT_EQ(s->height, 1080);
  EXPECT_FALSE(s->lock);
  EXPECT_EQ(ParseRpicamSpec("rpicam:width=1000", {}).error().message,
            "rpicam: width: must be a multiple of 64 (e.g. 640, 1280, 1920), got 1000");
  EXPECT_EQ(ParseRpicamSpec("rpicam:height=481", {}).error().message,
            "rpicam: height: must be even, got 481");
  EXPECT_EQ(ParseRpicamSpec("rpicam:fps=fast", {}).error().message,
            "rpicam: fps: expected a number in [0.1, 1000], got 'fast'");
  EXPECT_NE(ParseRpicamSpec("rpicam:shutter=100", {})
                .error()
                .message.find("rpicam: unknown key 'shutter'"),
            std::string::npos);
}

TEST(RpicamCommand, AsksForRawYuvMetadataAndTheLockedValues) {
  RpicamSpec spec;
  auto argv = RpicamCommand(spec, "/tmp/m", ExposureLock{9987, 2.16, 1.8, 1.5, 2.0});
  std::string line;
  for (const auto& a : argv) line += a + " ";
  for (const char* part :
       {"rpicam-vid ", "--codec yuv420 ", "--metadata /tmp/m --metadata-format txt ", "-o - ",
        "--timeout 0 ", "--flush ", "--shutter 9987 --gain 2.1600 --awbgains 1.8000,1.5000 ",
        "--autofocus-mode manual --lens-position 2.0000 ", "--width 1280 --height 720 "})
    EXPECT_NE(line.find(part), std::string::npos) << part << " in " << line;
  argv = RpicamCommand(spec, "/tmp/m", std::nullopt);
  line.clear();
  for (const auto& a : argv) line += a + " ";
  EXPECT_EQ(line.find("--shutter"), std::string::npos);
}

// The stand-in's runs: run-N.log holds its argv, then "k sensor_ns" lines.
struct FakeRun {
  std::string argv;
  std::vector<int64_t> sensor_ns;
};

FakeRun ReadRun(const std::filesystem::path& dir, int run) {
  FakeRun r;
  std::ifstream in(dir / ("run-" + std::to_string(run) + ".log"));
  std::getline(in, r.argv);
  int64_t k, ns;
  while (in >> k >> ns) r.sensor_ns.push_back(ns);
  return r;
}

RpicamSpec FakeSpec() {
  auto s = ParseRpicamSpec(
      std::string("rpicam:width=640,height=480,fps=30,settle=1.0,command=") + FAKE_RPICAM_VID, {});
  EXPECT_TRUE(s.ok()) << s.error().message;
  return *s;
}

TEST(RpicamFrameSource, LocksTheSettledExposureAndStampsFramesWithTheSensorTimestamp) {
  const auto dir = TempDir("rpicam");
  ::setenv("FAKE_RPICAM_DIR", dir.c_str(), 1);
  auto source = RpicamFrameSource::Open(FakeSpec());
  ::unsetenv("FAKE_RPICAM_DIR");
  ASSERT_TRUE(source.ok()) << source.error().message;
  auto& s = **source;
  // The settle run converged to 12000 us, gain 2, colour gains 1.9/1.6.
  ASSERT_TRUE(s.lock().has_value());
  EXPECT_NEAR(s.lock()->exposure_us, 12000, 120);
  EXPECT_NEAR(s.lock()->gain, 2.0, 0.02);
  EXPECT_NEAR(s.lock()->red_gain, 1.9, 0.02);
  EXPECT_NEAR(s.lock()->blue_gain, 1.6, 0.02);
  EXPECT_EQ(s.timestamp_source(), "sensor");

  const int kFrames = 8;
  std::vector<int64_t> captures;
  std::vector<cv::Mat> images;
  for (int i = 0; i < kFrames; ++i) {
    auto frame = s.Next();
    ASSERT_TRUE(frame.ok()) << frame.error().message;
    ASSERT_TRUE(frame->has_value());
    EXPECT_EQ((*frame)->index, i);
    EXPECT_EQ((*frame)->bgr.size(), cv::Size(640, 480));
    // The stand-in hands each frame out 25 ms after its exposure started.
    EXPECT_GE(s.last_latency_us(), 25000);
    captures.push_back((*frame)->capture_us);
    images.push_back((*frame)->bgr);
  }
  source->reset();  // the stand-in ends and writes its ground truth
  Segmenter segmenter(DefaultMarkerConfig());
  testing::MarkerScore score;
  const auto truth = ReadJsonLines(dir / "run-1.gt.jsonl");
  ASSERT_GE(truth.size(), images.size());
  for (size_t i = 0; i < images.size(); ++i)
    testing::ScoreFrame(segmenter.Segment(images[i]), truth[i], &score);
  const FakeRun settle = ReadRun(dir, 0), locked = ReadRun(dir, 1);
  EXPECT_EQ(settle.argv.find("--shutter"), std::string::npos);
  EXPECT_NE(locked.argv.find("--shutter 1"), std::string::npos) << locked.argv;
  EXPECT_NE(locked.argv.find("--awbgains 1.9"), std::string::npos) << locked.argv;
  ASSERT_GE(locked.sensor_ns.size(), static_cast<size_t>(kFrames));
  for (int i = 0; i < kFrames; ++i) {
    EXPECT_NEAR(static_cast<double>(captures[static_cast<size_t>(i)]),
                static_cast<double>(KernelClockToSteadyUs(locked.sensor_ns[static_cast<size_t>(i)],
                                                          KernelClock::kMonotonic)),
                5.0)
        << "frame " << i;
  }
  std::printf("found %d of %d fully visible markers, max error %.3f px\n", score.found, score.truth,
              score.max_error_px);
  // Locked frames look like the scene: the markers where the truth has them.
  EXPECT_GE(score.found, score.truth * 95 / 100) << score.found << " of " << score.truth;
  EXPECT_GT(score.truth, 20);
  EXPECT_LE(score.max_error_px, 0.3);
  EXPECT_EQ(score.false_ids, 0);
}

TEST(RpicamFrameSource, WithoutSensorTimestampsFramesAreStampedOnArrivalAndSaySo) {
  ::setenv("FAKE_RPICAM_NO_TIMESTAMP", "1", 1);
  RpicamSpec spec = FakeSpec();
  spec.lock = false;
  auto source = RpicamFrameSource::Open(spec);
  ::unsetenv("FAKE_RPICAM_NO_TIMESTAMP");
  ASSERT_TRUE(source.ok()) << source.error().message;
  EXPECT_FALSE((*source)->lock().has_value());
  EXPECT_EQ((*source)->timestamp_source(), "arrival");
  ASSERT_TRUE((*source)->Next().ok());  // may have been read while opening
  // The next frame is read inside Next(), so its arrival stamp falls within
  // the call (a bound on how long ago it was flakes on a busy machine).
  const int64_t before_us = core::SteadyNowUs();
  auto frame = (*source)->Next();
  const int64_t after_us = core::SteadyNowUs();
  ASSERT_TRUE(frame.ok()) << frame.error().message;
  EXPECT_EQ((*source)->last_latency_us(), 0);
  EXPECT_GE((*frame)->capture_us, before_us);
  EXPECT_LE((*frame)->capture_us, after_us);
}

TEST(RpicamFrameSource, ACameraThatStopsIsAnErrorWithItsExitStatus) {
  ::setenv("FAKE_RPICAM_EXIT_AFTER", "0", 1);
  auto source = RpicamFrameSource::Open(FakeSpec());
  ::unsetenv("FAKE_RPICAM_EXIT_AFTER");
  ASSERT_FALSE(source.ok());
  EXPECT_NE(source.error().message.find("rpicam: the frame stream ended"), std::string::npos)
      << source.error().message;
  EXPECT_NE(source.error().message.find("exited with status 3"), std::string::npos)
      << source.error().message;

  RpicamSpec missing = FakeSpec();
  missing.command = "/nonexistent/rpicam-vid";
  source = RpicamFrameSource::Open(missing);
  ASSERT_FALSE(source.ok());
  EXPECT_NE(source.error().message.find("rpicam: cannot start '/nonexistent/rpicam-vid'"),
            std::string::npos)
      << source.error().message;
}

}  // namespace
}  // namespace station::agent
