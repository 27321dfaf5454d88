// Verification metrics against ground truth: synthetic tip paths with known
// spread, and recordings of the synthetic rig.
#include "calib/verification.h"

#include <gtest/gtest.h>

#include <random>

#include "tests/support/synthetic_rig.h"

namespace station::calib {
namespace {

// 10 s of the probe held still, 30 fps, on the calib rig.
std::vector<TimedPoint> RestTip(double noise_px, unsigned seed) {
  const testing::Rig rig = testing::MakeRig(testing::CalibRigOptions(2));
  std::mt19937 rng(seed);
  const core::RigidTransform pose = testing::RandomToolPose(rig, rng, 0.3);
  const std::vector<core::RigidTransform> poses(300, pose);
  auto frames = testing::RecordTool(rig, rig.tool, poses, noise_px, rng);
  auto tip = TipPathFromRecording(frames, testing::RigCalibration(rig), rig.tool);
  EXPECT_TRUE(tip.ok()) << tip.error().message;
  return tip.ok() ? *tip : std::vector<TimedPoint>{};
}

// The tip is ~200 mm from the markers, so rotation noise dominates: on the
// 2-camera calib rig the tip jitter is ~2.3 mm per px of centroid noise.
// Static centroid noise of a blob at rest is a few hundredths of a pixel:
// 0.02 px passes the 0.1 mm target with a 2x margin, 0.5 px (a moving
// blob's noise) fails it by far.
TEST(MeasureJitter, RestRecordingOfTheRig) {
  auto quiet = MeasureJitter(RestTip(0.02, 1));
  ASSERT_TRUE(quiet.ok()) << quiet.error().message;
  std::printf("jitter at 0.02 px: %.4f mm RMS over %.2f s\n", quiet->rms_mm, quiet->duration_s);
  EXPECT_EQ(quiet->samples, 300);
  EXPECT_NEAR(quiet->duration_s, 300 * 0.033333, 0.01);  // 300 frame intervals
  EXPECT_LT(quiet->rms_mm, 0.05);
  EXPECT_GT(quiet->rms_mm, 0.01);  // noise is there, and seen
  auto noisy = MeasureJitter(RestTip(0.5, 2));
  ASSERT_TRUE(noisy.ok());
  std::printf("jitter at 0.5 px: %.4f mm RMS\n", noisy->rms_mm);
  EXPECT_GT(noisy->rms_mm, 0.5);
  EXPECT_FALSE(MeasureJitter({{0, {0, 0, 0}}}).ok());
}

TEST(MeasureWandLength, WandRecordingOfTheRig) {
  const auto cams = testing::CalibRigCameras(3);
  core::Calibration cal;
  cal.cameras = cams;
  auto frames = testing::WandRecording(cams, 250.0, 300, 0.3, 5);
  WandOptions options;
  options.wand_length_mm = 250.0;
  auto lengths = WandLengthsFromRecording(frames, cal, options);
  ASSERT_TRUE(lengths.ok()) << lengths.error().message;
  auto r = MeasureWandLength(*lengths, 250.0);
  ASSERT_TRUE(r.ok());
  std::printf("wand length: mean %+.3f mm, SD %.3f, p95 %.3f over %d\n", r->mean_error_mm, r->sd_mm,
              r->p95_abs_mm, r->samples);
  EXPECT_GT(r->samples, 250);
  EXPECT_LT(std::abs(r->mean_error_mm), 0.1);
  EXPECT_LT(r->p95_abs_mm, 0.8);
  EXPECT_GT(r->sd_mm, 0.01);
  // A 1% scale error (a wrong wand length) shows as a 2.5 mm mean error.
  auto wrong = MeasureWandLength(*lengths, 252.5);
  ASSERT_TRUE(wrong.ok());
  EXPECT_NEAR(wrong->mean_error_mm, -2.5, 0.1);
  EXPECT_FALSE(MeasureWandLength({250.0}, 250.0).ok());
  EXPECT_FALSE(MeasureWandLength({250.0, 251.0}, 0.0).ok());
}

TEST(MeasureWandLength, QuantilesOfKnownErrors) {
  std::vector<double> l;
  for (int i = 0; i <= 100; ++i) l.push_back(100.0 + (i % 2 ? 1 : -1) * i * 0.01);
  auto r = MeasureWandLength(l, 100.0);
  ASSERT_TRUE(r.ok());
  EXPECT_NEAR(r->p95_abs_mm, 0.95, 1e-9);
  EXPECT_NEAR(r->max_abs_mm, 1.0, 1e-12);
}

// `touches` rests of 1 s at a point (centres scattered by `spread_mm` per
// axis), lifted 40 mm between, plus rests elsewhere that are no touch.
std::vector<TimedPoint> TouchPath(int touches, double spread_mm, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> centre_noise(0.0, spread_mm), jitter(0.0, 0.03);
  const Eigen::Vector3d target(10, 20, 30);
  std::vector<TimedPoint> out;
  int64_t t = 0;
  auto rest = [&](const Eigen::Vector3d& c, int samples) {
    for (int i = 0; i < samples; ++i, t += 33'333)
      out.push_back({t, c + Eigen::Vector3d(jitter(rng), jitter(rng), jitter(rng))});
  };
  for (int k = 0; k < touches; ++k) {
    rest(target + Eigen::Vector3d(centre_noise(rng), centre_noise(rng), centre_noise(rng)), 30);
    for (int i = 1; i <= 10; ++i, t += 33'333)  // lift and come back
      out.push_back({t, target + Eigen::Vector3d(0, 0, 4.0 * (i <= 5 ? i * 2 : (10 - i) * 2))});
    if (k % 4 == 0) rest(target + Eigen::Vector3d(80, 0, 0), 20);  // parked elsewhere
  }
  return out;
}

TEST(MeasureRepeatability, CountsTouchesAndMeasuresSpread) {
  auto r = MeasureRepeatability(TouchPath(12, 0.2, 3));
  ASSERT_TRUE(r.ok()) << r.error().message;
  EXPECT_EQ(r->touches, 12);
  EXPECT_GE(r->rests, 12 + 3);
  // RMS 3D spread of centres with 0.2 mm per axis: ~0.35 mm (x sqrt(11/12)).
  EXPECT_NEAR(r->rms_spread_mm, 0.2 * std::sqrt(3.0), 0.12);
  auto few = MeasureRepeatability(TouchPath(6, 0.2, 4));
  ASSERT_FALSE(few.ok());
  EXPECT_NE(few.error().message.find("found 6 touches"), std::string::npos) << few.error().message;
}

TEST(SummariseLatency, MeanAndP95) {
  std::vector<int64_t> l;
  for (int i = 1; i <= 100; ++i) l.push_back(i * 1000);  // 1..100 ms
  auto r = SummariseLatency(l);
  ASSERT_TRUE(r.ok());
  EXPECT_NEAR(r->mean_ms, 50.5, 1e-9);
  EXPECT_NEAR(r->p95_ms, 95.05, 1e-9);
  EXPECT_NEAR(r->max_ms, 100.0, 1e-9);
  EXPECT_FALSE(SummariseLatency({}).ok());
}

TEST(SummariseLatency, TheServersPartWhenGiven) {
  auto r = SummariseLatency({40'000, 50'000, 60'000}, {200, 300, 400});
  ASSERT_TRUE(r.ok());
  EXPECT_NEAR(r->mean_ms, 50.0, 1e-9);
  ASSERT_TRUE(r->server_p95_ms.has_value());
  EXPECT_NEAR(*r->server_mean_ms, 0.3, 1e-9);
  EXPECT_NEAR(*r->server_p95_ms, 0.39, 1e-9);
  EXPECT_FALSE(SummariseLatency({40'000})->server_p95_ms.has_value());
}

// The bound is one frame period of the cameras plus the allowance: 15 fps
// sim cameras get 66.7 + 25 ms, a 60 fps rig 16.7 + 25 ms; a recording
// that does not tell assumes 30 fps; a fixed bound overrides.
TEST(VerificationReport, LatencyBoundFollowsTheFramePeriod) {
  const VerificationThresholds th;
  EXPECT_NEAR(th.LatencyBoundMs(1000.0 / 15), 91.67, 0.01);
  EXPECT_NEAR(th.LatencyBoundMs(1000.0 / 60), 41.67, 0.01);
  EXPECT_NEAR(th.LatencyBoundMs(std::nullopt), 58.33, 0.01);
  VerificationThresholds fixed;
  fixed.max_latency_p95_ms = 30;
  EXPECT_DOUBLE_EQ(fixed.LatencyBoundMs(1000.0 / 15), 30.0);

  LatencyResult l{300, 41.5, 57.1, 64.8, 0.2, 0.3, 1000.0 / 15};
  const core::Result<LatencyResult> at15 = l;
  const VerificationTest t = BuildVerificationReport(th, nullptr, nullptr, nullptr, &at15).tests[3];
  EXPECT_TRUE(t.pass) << t.summary;
  EXPECT_NE(
      t.summary.find("the server's part (the instant's last frame read to the pose) p95 0.3 ms"),
      std::string::npos)
      << t.summary;
  EXPECT_NE(t.summary.find("threshold p95 <= 91.7 ms (a 66.7 ms frame period + 25.0 ms)"),
            std::string::npos)
      << t.summary;
  l.frame_period_ms = 1000.0 / 60;  // the same figures from 60 fps cameras fail
  const core::Result<LatencyResult> at60 = l;
  EXPECT_FALSE(BuildVerificationReport(th, nullptr, nullptr, nullptr, &at60).tests[3].pass);
}

TEST(VerificationReport, VerdictsAndJson) {
  const core::Result<JitterResult> jitter = JitterResult{300, 10.0, 0.02, 0.06};
  const core::Result<WandLengthResult> length = WandLengthResult{200, 0.05, 0.2, 0.4, 0.7};
  const core::Result<RepeatabilityResult> repeat =
      MeasureRepeatability(TouchPath(5, 0.2, 9));  // too few: an error
  LatencyResult slow{100, 12.0, 35.0, 50.0};
  slow.frame_period_ms = 8.0;  // 120 fps cameras: the bound is 8 + 25 ms
  const core::Result<LatencyResult> latency = slow;
  VerificationReport r = BuildVerificationReport({}, &jitter, &length, &repeat, &latency);
  ASSERT_EQ(r.tests.size(), 4u);
  EXPECT_TRUE(r.tests[0].pass);
  EXPECT_TRUE(r.tests[1].pass);
  EXPECT_FALSE(r.tests[2].run);
  EXPECT_NE(r.tests[2].summary.find("found 5 touches"), std::string::npos);
  EXPECT_FALSE(r.tests[3].pass);  // p95 35 ms > 33
  EXPECT_FALSE(r.pass);
  const nlohmann::json j = nlohmann::json::parse(EncodeVerificationReport(r));
  EXPECT_EQ(j["pass"], false);
  EXPECT_EQ(j["tests"][0]["name"], "jitter");
  EXPECT_DOUBLE_EQ(j["tests"][0]["rms_mm"].get<double>(), 0.02);
  EXPECT_DOUBLE_EQ(j["tests"][3]["p95_ms"].get<double>(), 35.0);
  EXPECT_DOUBLE_EQ(j["thresholds"]["max_latency_p95_ms"].get<double>(), 33.0);
  EXPECT_DOUBLE_EQ(j["tests"][3]["frame_period_ms"].get<double>(), 8.0);
  // Too short a rest recording fails even with little jitter.
  const core::Result<JitterResult> short_rest = JitterResult{30, 1.0, 0.02, 0.05};
  const VerificationTest short_verdict =
      BuildVerificationReport({}, &short_rest, nullptr, nullptr, nullptr).tests[0];
  EXPECT_FALSE(short_verdict.pass);
  // ... and says by how much (1.0 s tracked, 10 s needed).
  EXPECT_NE(short_verdict.summary.find("tracked at rest for 1.0 s, 9.0 s short"), std::string::npos)
      << short_verdict.summary;
  const core::Result<LatencyResult> fast = LatencyResult{100, 12.0, 20.0, 25.0};
  const core::Result<RepeatabilityResult> good = MeasureRepeatability(TouchPath(12, 0.1, 10));
  EXPECT_TRUE(BuildVerificationReport({}, &jitter, &length, &good, &fast).pass);
}

}  // namespace
}  // namespace station::calib
