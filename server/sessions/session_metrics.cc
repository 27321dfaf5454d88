// Session metrics: segmenting, resampling, smoothing and differentiating the
// recorded tip path; counting views and shots.
#include "server/sessions/session_metrics.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

#include "core/check.h"

namespace station::server::sessions {
namespace {

using Eigen::Vector3d;

Vector3d Tip(const Sample& s) { return {s.tip[0], s.tip[1], s.tip[2]}; }

// Runs of visible samples without a gap longer than max_gap_us.
std::vector<std::span<const Sample>> VisibleSegments(std::span<const Sample> samples,
                                                     int64_t max_gap_us) {
  std::vector<std::span<const Sample>> out;
  size_t i = 0;
  while (i < samples.size()) {
    if (!samples[i].visible) {
      ++i;
      continue;
    }
    size_t j = i + 1;
    while (j < samples.size() && samples[j].visible &&
           samples[j].t_us - samples[j - 1].t_us <= max_gap_us) {
      ++j;
    }
    out.push_back(samples.subspan(i, j - i));
    i = j;
  }
  return out;
}

// Linear interpolation of a segment onto t0 + k * dt, k = 0..n-1.
std::vector<Vector3d> Resample(std::span<const Sample> segment, double dt_s) {
  // Times relative to the segment's start: absolute epoch microseconds as a
  // double would keep only ~0.2 us of resolution.
  const int64_t t0_us = segment.front().t_us;
  auto rel_s = [&](const Sample& s) { return static_cast<double>(s.t_us - t0_us) * 1e-6; };
  const double span_s = static_cast<double>(segment.back().t_us - segment.front().t_us) * 1e-6;
  // The epsilon keeps a grid point that lands on the last sample despite
  // rounding (e.g. exactly 1 s at 100 Hz).
  const auto n = static_cast<size_t>(std::floor(span_s / dt_s + 1e-9)) + 1;
  std::vector<Vector3d> out;
  out.reserve(n);
  if (segment.size() == 1) {
    out.push_back(Tip(segment.front()));
    return out;
  }
  size_t j = 0;  // segment[j] .. segment[j + 1] brackets t
  for (size_t k = 0; k < n; ++k) {
    const double t = static_cast<double>(k) * dt_s;
    while (j + 2 < segment.size() && rel_s(segment[j + 1]) <= t) ++j;
    const double ta = rel_s(segment[j]);
    const double tb = rel_s(segment[j + 1]);
    const double w = tb > ta ? std::clamp((t - ta) / (tb - ta), 0.0, 1.0) : 0.0;
    out.push_back((1.0 - w) * Tip(segment[j]) + w * Tip(segment[j + 1]));
  }
  return out;
}

}  // namespace

namespace internal {

std::vector<double> LowPassZeroPhase(std::span<const double> x, double cutoff_hz,
                                     double sample_hz) {
  const size_t n = x.size();
  if (n < 2 || cutoff_hz <= 0) return {x.begin(), x.end()};
  // Bilinear transform of the analogue 2nd-order Butterworth with frequency
  // pre-warping, K = tan(pi fc / fs) (e.g. Smith, Introduction to Digital
  // Filters, "Bilinear transformation").
  const double k = std::tan(std::numbers::pi * std::min(cutoff_hz, 0.49 * sample_hz) / sample_hz);
  const double norm = 1.0 / (1.0 + std::numbers::sqrt2 * k + k * k);
  const double b0 = k * k * norm, b1 = 2.0 * b0, b2 = b0;
  const double a1 = 2.0 * (k * k - 1.0) * norm;
  const double a2 = (1.0 - std::numbers::sqrt2 * k + k * k) * norm;

  // Odd reflection about each end (as scipy's filtfilt) continues the local
  // trend, so the start-up transient does not bend the path's ends.
  // 5 / fc seconds: the start-up transient (time constant 1 / (sqrt(2) pi fc))
  // has decayed by e^-22 when the signal proper begins.
  const size_t pad = std::min(n - 1, static_cast<size_t>(std::ceil(5.0 * sample_hz / cutoff_hz)));
  std::vector<double> ext;
  ext.reserve(n + 2 * pad);
  for (size_t i = pad; i >= 1; --i) ext.push_back(2.0 * x[0] - x[i]);
  ext.insert(ext.end(), x.begin(), x.end());
  for (size_t i = 1; i <= pad; ++i) ext.push_back(2.0 * x[n - 1] - x[n - 1 - i]);

  auto pass = [&](std::vector<double>& v) {
    // Start in the steady state of a constant input v[0] (unit DC gain).
    double x1 = v[0], x2 = v[0], y1 = v[0], y2 = v[0];
    for (double& value : v) {
      const double y = b0 * value + b1 * x1 + b2 * x2 - a1 * y1 - a2 * y2;
      x2 = x1;
      x1 = value;
      y2 = y1;
      y1 = y;
      value = y;
    }
  };
  pass(ext);
  std::reverse(ext.begin(), ext.end());
  pass(ext);
  std::reverse(ext.begin(), ext.end());
  return {ext.begin() + static_cast<std::ptrdiff_t>(pad),
          ext.begin() + static_cast<std::ptrdiff_t>(pad + n)};
}

}  // namespace internal

core::Status MetricsOptions::Validate() const {
  if (!(max_gap_s > 0)) return core::Fail("metrics: max_gap_s must be positive");
  if (!(resample_hz >= 10 && resample_hz <= 10000))
    return core::Fail("metrics: resample_hz must be in [10, 10000]");
  if (!(cutoff_hz >= 0 && cutoff_hz < resample_hz / 2))
    return core::Fail("metrics: cutoff_hz must be in [0, resample_hz / 2)");
  if (!(pulse_s >= 0)) return core::Fail("metrics: pulse_s must be >= 0");
  if (!(angle_band_deg >= 1 && angle_band_deg <= 90))
    return core::Fail("metrics: angle_band_deg must be in [1, 90]");
  return core::OkStatus();
}

namespace {

// The interval the metrics cover: the session's start and stop, or its
// samples' span when no stop time was recorded.
struct Span {
  int64_t start_us = 0;
  int64_t stop_us = 0;
};

Span SessionSpan(const MetricsInput& in) {
  Span span{in.started_us, in.stopped_us};
  if (span.stop_us <= span.start_us && !in.samples.empty()) {
    span.start_us = in.samples.front().t_us;
    span.stop_us = in.samples.back().t_us;
  }
  return span;
}

// Visible time: each visible sample stands for the interval to the next
// sample, unless that is a gap (tracking lost without invisible poses).
void AddVisibleTime(std::span<const Sample> samples, int64_t max_gap_us, SessionMetrics& m) {
  for (size_t i = 0; i < samples.size(); ++i) {
    if (!samples[i].visible) continue;
    ++m.visible_samples;
    if (i + 1 < samples.size()) {
      const int64_t dt = samples[i + 1].t_us - samples[i].t_us;
      if (dt > 0 && dt <= max_gap_us) m.visible_time_s += static_cast<double>(dt) * 1e-6;
    }
  }
  m.visible_fraction = m.duration_s > 0 ? std::min(1.0, m.visible_time_s / m.duration_s) : 0.0;
}

// Sums over the visible segments from which speed and jerk follow.
struct KinematicSums {
  double moving_time_s = 0;
  double jerk_sq_integral = 0;
  int64_t jerk_count = 0;
};

// Zero-phase low-pass of each axis (no smoothing for cutoff 0).
void Smooth(std::vector<Vector3d>& p, const MetricsOptions& options) {
  if (options.cutoff_hz <= 0) return;
  const size_t n = p.size();
  std::vector<double> axis(n);
  for (int a = 0; a < 3; ++a) {
    for (size_t i = 0; i < n; ++i) axis[i] = p[i][a];
    const auto smooth = internal::LowPassZeroPhase(axis, options.cutoff_hz, options.resample_hz);
    for (size_t i = 0; i < n; ++i) p[i][a] = smooth[i];
  }
}

// Path length, peak speed and the jerk integral of one uniformly sampled,
// smoothed segment.
void AddSegmentKinematics(const std::vector<Vector3d>& p, double dt, KinematicSums& sums,
                          SessionMetrics& m) {
  const size_t n = p.size();
  sums.moving_time_s += static_cast<double>(n - 1) * dt;
  for (size_t i = 0; i + 1 < n; ++i) m.path_length_mm += (p[i + 1] - p[i]).norm();
  // Central differences: speed O(dt^2); jerk with the 5-point stencil
  // (x[i+2] - 2x[i+1] + 2x[i-1] - x[i-2]) / (2 dt^3).
  for (size_t i = 1; i + 1 < n; ++i) {
    m.peak_speed_mm_s = std::max(m.peak_speed_mm_s, ((p[i + 1] - p[i - 1]) / (2 * dt)).norm());
  }
  if (n == 2) m.peak_speed_mm_s = std::max(m.peak_speed_mm_s, (p[1] - p[0]).norm() / dt);
  for (size_t i = 2; i + 2 < n; ++i) {
    const Vector3d jerk =
        (p[i + 2] - 2.0 * p[i + 1] + 2.0 * p[i - 1] - p[i - 2]) / (2.0 * dt * dt * dt);
    sums.jerk_sq_integral += jerk.squaredNorm() * dt;
    ++sums.jerk_count;
  }
}

// Kinematics on the smoothed, uniformly resampled visible segments; the log
// dimensionless jerk after Hogan & Sternad (2009).
void AddKinematics(std::span<const Sample> samples, int64_t max_gap_us,
                   const MetricsOptions& options, SessionMetrics& m) {
  const double dt = 1.0 / options.resample_hz;
  KinematicSums sums;
  for (auto segment : VisibleSegments(samples, max_gap_us)) {
    std::vector<Vector3d> p = Resample(segment, dt);
    if (p.size() < 2) continue;
    Smooth(p, options);
    AddSegmentKinematics(p, dt, sums, m);
  }
  if (sums.moving_time_s > 0) m.mean_speed_mm_s = m.path_length_mm / sums.moving_time_s;
  if (sums.jerk_count > 0) {
    m.rms_jerk_mm_s3 = std::sqrt(sums.jerk_sq_integral / sums.moving_time_s);
    if (m.path_length_mm > 1e-9 && sums.jerk_sq_integral > 0) {
      const double dimensionless = std::pow(sums.moving_time_s, 5) /
                                   (m.path_length_mm * m.path_length_mm) * sums.jerk_sq_integral;
      m.log_dimensionless_jerk = -std::log(dimensionless);
    }
  }
}

// View changes, time per view, shots and exposure. A `view` message that
// names the view already shown is no change; in live mode every change is a
// shot and the whole session is exposure.
void AddViewsAndExposure(const MetricsInput& in, Span span, const MetricsOptions& options,
                         SessionMetrics& m) {
  std::string current = in.initial_view;
  int64_t since_us = span.start_us;
  for (const Event& e : in.events) {
    if (e.kind == EventKind::kShot) {
      if (in.mode == SessionMode::kRealistic) ++m.shots;
      continue;
    }
    if (e.view == current) continue;
    const int64_t at = std::clamp(e.t_us, span.start_us, std::max(span.start_us, span.stop_us));
    if (!current.empty())
      m.time_per_view_s[ParseCarmViewText(current).id] += static_cast<double>(at - since_us) * 1e-6;
    current = e.view;
    since_us = at;
    ++m.view_changes;
  }
  if (!current.empty() && span.stop_us > since_us) {
    m.time_per_view_s[ParseCarmViewText(current).id] +=
        static_cast<double>(span.stop_us - since_us) * 1e-6;
  }
  if (in.mode == SessionMode::kLive) {
    m.shots = m.view_changes;
    m.exposure_s = m.duration_s;
  } else {
    m.exposure_s = static_cast<double>(m.shots) * options.pulse_s;
  }
}

// The session's shots with their C-arm positions, counted as
// AddViewsAndExposure counts them: each change in live mode, each `shot` in
// realistic mode (at its own angles, else where the C-arm last stopped).
std::vector<CarmShot> CarmShots(const MetricsInput& in) {
  std::vector<CarmShot> shots;
  std::string current = in.initial_view;
  for (const Event& e : in.events) {
    if (e.kind == EventKind::kShot) {
      if (in.mode != SessionMode::kRealistic) continue;
      CarmPosition at = ParseCarmViewText(e.view);
      if (!at.angles) at.angles = ParseCarmViewText(current).angles;
      shots.push_back({e.t_us, std::move(at)});
      continue;
    }
    if (e.view == current) continue;
    current = e.view;
    if (in.mode == SessionMode::kLive) shots.push_back({e.t_us, ParseCarmViewText(e.view)});
  }
  return shots;
}

// Time per angle band: each position with angles holds from its event to
// the next change (or the stop); positions without angles are left out.
void AddAngleBands(const MetricsInput& in, Span span, const std::vector<CarmShot>& shots,
                   double band_deg, SessionMetrics& m) {
  std::map<std::pair<double, double>, AngleBand> bands;
  const auto band_of = [&](const core::CarmAngles& a) -> AngleBand& {
    const double o = BandCentreDeg(a.orbital_deg, band_deg);
    const double g = BandCentreDeg(a.angular_deg, band_deg);
    AngleBand& b = bands[{o, g}];
    b.orbital_deg = o;
    b.angular_deg = g;
    return b;
  };
  std::string current = in.initial_view;
  int64_t since_us = span.start_us;
  const auto close = [&](int64_t until_us) {
    const auto angles = ParseCarmViewText(current).angles;
    if (angles && until_us > since_us)
      band_of(*angles).seconds += static_cast<double>(until_us - since_us) * 1e-6;
  };
  for (const Event& e : in.events) {
    if (e.kind != EventKind::kView || e.view == current) continue;
    const int64_t at = std::clamp(e.t_us, span.start_us, std::max(span.start_us, span.stop_us));
    close(at);
    current = e.view;
    since_us = at;
    if (ParseCarmViewText(current).angles) ++m.carm_positions;
  }
  close(span.stop_us);
  for (const CarmShot& shot : shots) {
    if (shot.position.angles) ++band_of(*shot.position.angles).shots;
    if (shot.position.id == "custom") ++m.non_preset_shots;
  }
  m.angle_band_deg = band_deg;
  for (auto& [key, band] : bands) m.time_per_angle_band.push_back(band);
}

// The closest visible tip approach to each CT target (targets never
// approached are left out).
void AddTargetApproaches(const MetricsInput& in, SessionMetrics& m) {
  for (const Target& target : in.targets) {
    TargetApproach approach{target.name, std::numeric_limits<double>::infinity(), 0};
    for (const Sample& s : in.samples) {
      if (!s.visible) continue;
      const double d = (Tip(s) - target.position_in_world).norm();
      if (d < approach.closest_mm) {
        approach.closest_mm = d;
        approach.t_us = s.t_us;
      }
    }
    if (std::isfinite(approach.closest_mm)) m.targets.push_back(approach);
  }
}

}  // namespace

SessionMetrics ComputeMetrics(const MetricsInput& in, const MetricsOptions& options) {
  STATION_CHECK(options.Validate().ok(), "invalid MetricsOptions");
  SessionMetrics m;
  const auto max_gap_us = static_cast<int64_t>(options.max_gap_s * 1e6);
  const Span span = SessionSpan(in);
  m.duration_s = static_cast<double>(std::max<int64_t>(0, span.stop_us - span.start_us)) * 1e-6;
  m.samples = static_cast<int64_t>(in.samples.size());
  AddVisibleTime(in.samples, max_gap_us, m);
  AddKinematics(in.samples, max_gap_us, options, m);
  AddViewsAndExposure(in, span, options, m);
  AddTargetApproaches(in, m);
  const std::vector<CarmShot> shots = CarmShots(in);
  AddAngleBands(in, span, shots, options.angle_band_deg, m);
  m.target_views = ScoreTargetViews(in.target_views, shots);
  return m;
}

nlohmann::json MetricsToJson(const SessionMetrics& m) {
  nlohmann::json targets = nlohmann::json::array();
  for (const auto& t : m.targets) {
    targets.push_back({{"name", t.name}, {"closest_mm", t.closest_mm}, {"t_us", t.t_us}});
  }
  nlohmann::json per_view = nlohmann::json::object();
  for (const auto& [view, seconds] : m.time_per_view_s) per_view[view] = seconds;
  nlohmann::json j = {{"duration_s", m.duration_s},
                      {"samples", m.samples},
                      {"visible_samples", m.visible_samples},
                      {"visible_time_s", m.visible_time_s},
                      {"visible_fraction", m.visible_fraction},
                      {"path_length_mm", m.path_length_mm},
                      {"mean_speed_mm_s", m.mean_speed_mm_s},
                      {"peak_speed_mm_s", m.peak_speed_mm_s},
                      {"rms_jerk_mm_s3", m.rms_jerk_mm_s3},
                      {"log_dimensionless_jerk", nullptr},
                      {"view_changes", m.view_changes},
                      {"shots", m.shots},
                      {"exposure_s", m.exposure_s},
                      {"time_per_view_s", per_view},
                      {"targets", targets}};
  if (m.log_dimensionless_jerk) j["log_dimensionless_jerk"] = *m.log_dimensionless_jerk;
  nlohmann::json bands = nlohmann::json::array();
  for (const auto& b : m.time_per_angle_band) {
    bands.push_back({{"orbital", b.orbital_deg},
                     {"angular", b.angular_deg},
                     {"seconds", b.seconds},
                     {"shots", b.shots}});
  }
  j["angle_band_deg"] = m.angle_band_deg;
  j["time_per_angle_band"] = bands;
  j["carm_positions"] = m.carm_positions;
  j["non_preset_shots"] = m.non_preset_shots;
  j["target_views"] = TargetViewScoresToJson(m.target_views);
  return j;
}

}  // namespace station::server::sessions
