// Tests of the session metrics against values computed by hand for scripted
// paths (formulas in the comments).
#include "server/sessions/session_metrics.h"

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <numbers>
#include <random>

namespace station::server::sessions {
namespace {

using Eigen::Vector3d;
constexpr double kPi = std::numbers::pi;

// Samples of `path(t_s)` every `dt_us` from t0 to t1 inclusive.
std::vector<Sample> Script(int64_t t0_us, int64_t t1_us, int64_t dt_us,
                           const std::function<Vector3d(double)>& path, bool visible = true) {
  std::vector<Sample> out;
  for (int64_t t = t0_us; t <= t1_us; t += dt_us) {
    Sample s;
    s.t_us = t;
    s.visible = visible;
    const Vector3d p = path(static_cast<double>(t) * 1e-6);
    for (int k = 0; k < 3; ++k) s.tip[k] = p[k];
    out.push_back(s);
  }
  return out;
}

MetricsInput Input(const std::vector<Sample>& samples, int64_t start_us, int64_t stop_us) {
  MetricsInput in;
  in.started_us = start_us;
  in.stopped_us = stop_us;
  in.samples = samples;
  return in;
}

TEST(ComputeMetrics, StraightLineAtConstantSpeed) {
  // 50 mm/s along x for 2 s: L = 100 mm, every speed 50 mm/s, no jerk.
  const auto samples =
      Script(0, 2'000'000, 10'000, [](double t) { return Vector3d(50 * t, 0, 0); });
  const SessionMetrics m = ComputeMetrics(Input(samples, 0, 2'000'000));
  EXPECT_DOUBLE_EQ(m.duration_s, 2.0);
  EXPECT_EQ(m.samples, 201);
  EXPECT_NEAR(m.path_length_mm, 100.0, 1e-6);
  EXPECT_NEAR(m.mean_speed_mm_s, 50.0, 1e-6);
  EXPECT_NEAR(m.peak_speed_mm_s, 50.0, 1e-6);
  EXPECT_LT(m.rms_jerk_mm_s3, 1e-3);  // of 50 mm/s over 2 s: none
  EXPECT_NEAR(m.visible_time_s, 2.0, 1e-9);
  EXPECT_NEAR(m.visible_fraction, 1.0, 1e-9);
}

// Minimum-jerk reach (Flash & Hogan 1985) of A = 100 mm in D = 1 s, with
// 0.5 s at rest before and after: x = A (10 s^3 - 15 s^4 + 6 s^5), s = t / D.
// Jerk = (60 A / D^3)(1 - 6 s + 6 s^2), so integral jerk^2 dt
// = 3600 A^2 / D^5 * integral_0^1 (1 - 6s + 6s^2)^2 ds = 3600 * 0.2 * A^2 / D^5
// = 7.2e6 mm^2/s^5. Over the T = 2 s segment, L = A:
// DJ = T^5 / L^2 * 7.2e6 = 32 * 720 = 23040, LDLJ = -ln(23040) = -10.045;
// RMS jerk = sqrt(7.2e6 / 2) = 1897.4 mm/s^3; peak speed 1.875 A / D =
// 187.5 mm/s; mean speed L / T = 50 mm/s.
Vector3d MinimumJerk(double t) {
  const double s = std::clamp(t - 0.5, 0.0, 1.0);
  const double x = 100.0 * (10 * std::pow(s, 3) - 15 * std::pow(s, 4) + 6 * std::pow(s, 5));
  return Vector3d(x, x, 0) / std::numbers::sqrt2;
}

TEST(ComputeMetrics, MinimumJerkReachMatchesClosedForm) {
  // Sampled and resampled at 1 kHz: the jerk stencil spans 4 ms, so the
  // jumps of jerk at the start and end of the reach cost well under 1 %.
  const auto samples = Script(0, 2'000'000, 1'000, MinimumJerk);
  MetricsOptions raw;
  raw.cutoff_hz = 0;  // the closed form has no noise to remove
  raw.resample_hz = 1000;
  const SessionMetrics m = ComputeMetrics(Input(samples, 0, 2'000'000), raw);
  EXPECT_NEAR(m.path_length_mm, 100.0, 1e-6);
  EXPECT_NEAR(m.mean_speed_mm_s, 50.0, 1e-6);
  EXPECT_NEAR(m.peak_speed_mm_s, 187.5, 0.01);
  EXPECT_NEAR(m.rms_jerk_mm_s3, 1897.4, 0.005 * 1897.4);
  ASSERT_TRUE(m.log_dimensionless_jerk.has_value());
  EXPECT_NEAR(*m.log_dimensionless_jerk, -std::log(23040.0), 0.01);
  // With the defaults (100 Hz, 6 Hz low-pass) the values barely move: the
  // filter only rounds the jerk jumps at the ends of the reach.
  const auto coarse = Script(0, 2'000'000, 10'000, MinimumJerk);
  const SessionMetrics smooth = ComputeMetrics(Input(coarse, 0, 2'000'000));
  EXPECT_NEAR(smooth.path_length_mm, 100.0, 0.2);
  EXPECT_NEAR(smooth.peak_speed_mm_s, 187.5, 0.02 * 187.5);
  EXPECT_NEAR(*smooth.log_dimensionless_jerk, -std::log(23040.0), 0.2);
}

TEST(ComputeMetrics, CircleHasConstantSpeed) {
  // r = 50 mm, one turn in 4 s: L = 2 pi r = 314.159 mm, speed 2 pi r / 4.
  const auto samples = Script(0, 4'000'000, 8'333, [](double t) {
    return Vector3d(50 * std::cos(kPi * t / 2), 50 * std::sin(kPi * t / 2), 5);
  });
  const SessionMetrics m = ComputeMetrics(Input(samples, 0, 4'000'000));
  const double turn_s = static_cast<double>(samples.back().t_us) * 1e-6;
  EXPECT_NEAR(m.path_length_mm, 2 * kPi * 50 * turn_s / 4, 0.005 * 314.159);
  EXPECT_NEAR(m.mean_speed_mm_s, 2 * kPi * 50 / 4, 0.005 * 78.54);
  EXPECT_NEAR(m.peak_speed_mm_s, 2 * kPi * 50 / 4, 0.01 * 78.54);
}

TEST(ComputeMetrics, SmoothingRemovesTrackingJitter) {
  const unsigned seed = 20261213;
  SCOPED_TRACE("seed " + std::to_string(seed));
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, 0.1);  // 0.1 mm per axis, as tracking jitter
  auto samples = Script(0, 4'000'000, 8'333, [](double t) { return Vector3d(20 * t, 0, 0); });
  for (auto& s : samples)
    for (double& v : s.tip) v += noise(rng);
  MetricsOptions raw;
  raw.cutoff_hz = 0;
  const SessionMetrics noisy = ComputeMetrics(Input(samples, 0, 4'000'000), raw);
  const SessionMetrics smooth = ComputeMetrics(Input(samples, 0, 4'000'000));
  // True path 80 mm; jitter inflates the raw one by far more than smoothing leaves.
  EXPECT_GT(noisy.path_length_mm, 100.0);
  EXPECT_NEAR(smooth.path_length_mm, 80.0, 0.03 * 80.0);
  EXPECT_NEAR(smooth.mean_speed_mm_s, 20.0, 0.03 * 20.0);
  EXPECT_LT(smooth.peak_speed_mm_s, 30.0);
  EXPECT_GT(noisy.rms_jerk_mm_s3, 100 * smooth.rms_jerk_mm_s3);
}

TEST(ComputeMetrics, VisibilityGapsSplitThePath) {
  // 10 mm/s along x. Visible 0-990 ms (100 samples), invisible 1000-1490 ms,
  // visible 1500-1990 ms, nothing until a visible run 3000-3490 ms.
  const auto x = [](double t) { return Vector3d(10 * t, 0, 0); };
  std::vector<Sample> samples = Script(0, 990'000, 10'000, x);
  for (auto& s : Script(1'000'000, 1'490'000, 10'000, x, false)) samples.push_back(s);
  for (auto& s : Script(1'500'000, 1'990'000, 10'000, x)) samples.push_back(s);
  for (auto& s : Script(3'000'000, 3'490'000, 10'000, x)) samples.push_back(s);
  MetricsOptions raw;
  raw.cutoff_hz = 0;
  const SessionMetrics m = ComputeMetrics(Input(samples, 0, 3'500'000), raw);
  // Visible time: 100 x 10 ms (the last visible sample of the first run is
  // followed by an invisible one 10 ms later) + 49 x 10 ms + 49 x 10 ms; the
  // 1010 ms hole is a gap.
  EXPECT_NEAR(m.visible_time_s, 1.98, 1e-9);
  EXPECT_NEAR(m.visible_fraction, 1.98 / 3.5, 1e-9);
  EXPECT_EQ(m.visible_samples, 200);
  // Path per segment: 9.9 + 4.9 + 4.9 mm over 0.99 + 0.49 + 0.49 s.
  EXPECT_NEAR(m.path_length_mm, 19.7, 1e-6);
  EXPECT_NEAR(m.mean_speed_mm_s, 10.0, 1e-6);
}

TEST(ComputeMetrics, CountsViewChangesShotsAndTimePerView) {
  const std::vector<Event> events = {{2'000'000, EventKind::kView, "lat"},
                                     {3'000'000, EventKind::kView, "lat"},  // no change
                                     {6'000'000, EventKind::kView, "ap"},
                                     {7'000'000, EventKind::kShot, "ap"}};
  MetricsInput in;
  in.started_us = 0;
  in.stopped_us = 10'000'000;
  in.initial_view = "ap";
  in.events = events;
  in.mode = SessionMode::kLive;
  const SessionMetrics live = ComputeMetrics(in);
  EXPECT_EQ(live.view_changes, 2);
  EXPECT_EQ(live.shots, 2);                 // each change in live mode
  EXPECT_DOUBLE_EQ(live.exposure_s, 10.0);  // live fluoroscopy all along
  EXPECT_DOUBLE_EQ(live.time_per_view_s.at("ap"), 2.0 + 4.0);
  EXPECT_DOUBLE_EQ(live.time_per_view_s.at("lat"), 4.0);

  in.mode = SessionMode::kRealistic;
  MetricsOptions options;
  options.pulse_s = 0.25;
  const SessionMetrics realistic = ComputeMetrics(in, options);
  EXPECT_EQ(realistic.view_changes, 2);
  EXPECT_EQ(realistic.shots, 1);
  EXPECT_DOUBLE_EQ(realistic.exposure_s, 0.25);

  in.initial_view.clear();
  const SessionMetrics unknown_start = ComputeMetrics(in);
  EXPECT_EQ(unknown_start.time_per_view_s.size(), 2u);
  EXPECT_DOUBLE_EQ(unknown_start.time_per_view_s.at("lat"), 4.0);
  EXPECT_DOUBLE_EQ(unknown_start.time_per_view_s.at("ap"), 4.0);
}

TEST(ComputeMetrics, ClosestApproachToTargets) {
  // Along x at y = 3: the closest approach to (5, 0, 0) is 3 mm at x = 5.
  const auto samples =
      Script(0, 1'000'000, 100'000, [](double t) { return Vector3d(10 * t, 3, 0); });
  const std::vector<Target> targets = {{"lesion", Vector3d(5, 0, 0)}, {"far", Vector3d(0, 0, 40)}};
  MetricsInput in = Input(samples, 0, 1'000'000);
  in.targets = targets;
  const SessionMetrics m = ComputeMetrics(in);
  ASSERT_EQ(m.targets.size(), 2u);
  EXPECT_EQ(m.targets[0].name, "lesion");
  EXPECT_NEAR(m.targets[0].closest_mm, 3.0, 1e-9);
  EXPECT_EQ(m.targets[0].t_us, 500'000);
  EXPECT_NEAR(m.targets[1].closest_mm, std::hypot(3.0, 40.0), 1e-9);
  EXPECT_EQ(m.targets[1].t_us, 0);
}

TEST(ComputeMetrics, EmptySessionIsAllZero) {
  MetricsInput in;
  in.started_us = 5;
  in.stopped_us = 5;
  const SessionMetrics m = ComputeMetrics(in);
  EXPECT_EQ(m.duration_s, 0.0);
  EXPECT_EQ(m.path_length_mm, 0.0);
  EXPECT_FALSE(m.log_dimensionless_jerk.has_value());
  const auto j = MetricsToJson(m);
  EXPECT_TRUE(j["log_dimensionless_jerk"].is_null());
  EXPECT_EQ(j["shots"], 0);
}

TEST(MetricsToJson, NamesEveryMetric) {
  const auto samples = Script(0, 1'000'000, 10'000, MinimumJerk);
  const auto j = MetricsToJson(ComputeMetrics(Input(samples, 0, 1'000'000)));
  for (const char* key : {"duration_s", "path_length_mm", "mean_speed_mm_s", "peak_speed_mm_s",
                          "rms_jerk_mm_s3", "log_dimensionless_jerk", "visible_time_s", "shots",
                          "view_changes", "exposure_s", "time_per_view_s", "targets"}) {
    EXPECT_TRUE(j.contains(key)) << key;
  }
  EXPECT_TRUE(j["log_dimensionless_jerk"].is_number());
}

TEST(MetricsOptions, Validates) {
  EXPECT_TRUE(MetricsOptions{}.Validate().ok());
  MetricsOptions o;
  o.cutoff_hz = 60;  // above Nyquist of 100 Hz resampling
  EXPECT_FALSE(o.Validate().ok());
  o = MetricsOptions{};
  o.max_gap_s = 0;
  EXPECT_FALSE(o.Validate().ok());
  o = MetricsOptions{};
  o.pulse_s = -1;
  EXPECT_FALSE(o.Validate().ok());
}

TEST(LowPassZeroPhase, KeepsLinesAndHalvesAmplitudeAtCutoff) {
  const double fs = 100, fc = 5;
  std::vector<double> ramp(300), sine(2000), fast(2000);
  for (size_t i = 0; i < ramp.size(); ++i) ramp[i] = 3.0 + 0.7 * static_cast<double>(i);
  for (size_t i = 0; i < sine.size(); ++i) {
    sine[i] = std::sin(2 * kPi * fc * static_cast<double>(i) / fs);
    fast[i] = std::sin(2 * kPi * 4 * fc * static_cast<double>(i) / fs);
  }
  const auto r = internal::LowPassZeroPhase(ramp, fc, fs);
  for (size_t i = 0; i < ramp.size(); ++i) EXPECT_NEAR(r[i], ramp[i], 1e-6) << i;
  // Forward and backward: |H(fc)|^2 = 1/2 for a Butterworth, and no phase.
  const auto s = internal::LowPassZeroPhase(sine, fc, fs);
  double peak = 0, phase_error = 0;
  for (size_t i = 500; i < 1500; ++i) {
    peak = std::max(peak, std::abs(s[i]));
    phase_error = std::max(phase_error, std::abs(s[i] - 0.5 * sine[i]));
  }
  EXPECT_NEAR(peak, 0.5, 0.01);
  EXPECT_LT(phase_error, 0.01);
  // At 4 fc: |H|^2 = 1 / (1 + 4^4) ~ 0.004.
  const auto f = internal::LowPassZeroPhase(fast, fc, fs);
  double fast_peak = 0;
  for (size_t i = 500; i < 1500; ++i) fast_peak = std::max(fast_peak, std::abs(f[i]));
  EXPECT_LT(fast_peak, 0.01);
}

}  // namespace
}  // namespace station::server::sessions
