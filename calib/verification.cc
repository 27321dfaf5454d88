// Verification metrics, their verdicts and the report's JSON.
#include "calib/verification.h"

#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>
#include <numeric>
#include <set>

#include "core/triangulation.h"

namespace station::calib {
namespace {

using core::Fail;
using core::Result;

std::string Fixed(double v, int digits = 3) {
  char buf[48];
  std::snprintf(buf, sizeof(buf), "%.*f", digits, v);
  return buf;
}

// The q-quantile (0..1) by linear interpolation between order statistics.
double Quantile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  const double pos = q * static_cast<double>(v.size() - 1);
  const size_t i = static_cast<size_t>(std::floor(pos));
  const size_t j = std::min(i + 1, v.size() - 1);
  return v[i] + (pos - static_cast<double>(i)) * (v[j] - v[i]);
}

Eigen::Vector3d Mean(const std::vector<Eigen::Vector3d>& v) {
  Eigen::Vector3d m = Eigen::Vector3d::Zero();
  for (const auto& x : v) m += x;
  return m / static_cast<double>(std::max<size_t>(v.size(), 1));
}

}  // namespace

Result<JitterResult> MeasureJitter(const std::vector<TimedPoint>& tip) {
  if (tip.size() < 2)
    return Fail("jitter: " + std::to_string(tip.size()) + " tip samples, at least 2 needed");
  std::vector<Eigen::Vector3d> p;
  int64_t t0 = tip.front().t_us, t1 = tip.front().t_us;
  for (const auto& s : tip) {
    p.push_back(s.p);
    t0 = std::min(t0, s.t_us);
    t1 = std::max(t1, s.t_us);
  }
  const Eigen::Vector3d mean = Mean(p);
  JitterResult r;
  r.samples = static_cast<int>(p.size());
  // N samples at a steady rate cover N intervals, not N - 1: a 10 s
  // recording at 15 fps spans 9.93 s from its first sample to its last.
  const double span_s = static_cast<double>(t1 - t0) * 1e-6;
  r.duration_s = span_s * static_cast<double>(p.size()) / static_cast<double>(p.size() - 1);
  double sum2 = 0;
  for (const auto& x : p) {
    sum2 += (x - mean).squaredNorm();
    r.max_mm = std::max(r.max_mm, (x - mean).norm());
  }
  r.rms_mm = std::sqrt(sum2 / static_cast<double>(p.size()));
  return r;
}

Result<WandLengthResult> MeasureWandLength(const std::vector<double>& lengths_mm,
                                           double true_length_mm) {
  if (!(true_length_mm > 0)) return Fail("wand length: the true length must be > 0 mm");
  if (lengths_mm.size() < 2)
    return Fail("wand length: " + std::to_string(lengths_mm.size()) +
                " wand samples, at least 2 needed");
  std::vector<double> err, abs_err;
  for (double l : lengths_mm) {
    err.push_back(l - true_length_mm);
    abs_err.push_back(std::abs(l - true_length_mm));
  }
  const double n = static_cast<double>(err.size());
  WandLengthResult r;
  r.samples = static_cast<int>(err.size());
  r.mean_error_mm = std::accumulate(err.begin(), err.end(), 0.0) / n;
  double var = 0;
  for (double e : err) var += (e - r.mean_error_mm) * (e - r.mean_error_mm);
  r.sd_mm = std::sqrt(var / (n - 1.0));
  r.p95_abs_mm = Quantile(abs_err, 0.95);
  r.max_abs_mm = *std::max_element(abs_err.begin(), abs_err.end());
  return r;
}

namespace {

// Rest periods of the tip, in time order: maximal runs whose samples all
// lie within rest_radius_mm of the run's mean, lasting min_rest_s or more.
std::vector<Eigen::Vector3d> RestCentres(std::vector<TimedPoint> tip,
                                         const RepeatabilityOptions& o) {
  std::sort(tip.begin(), tip.end(),
            [](const TimedPoint& a, const TimedPoint& b) { return a.t_us < b.t_us; });
  std::vector<Eigen::Vector3d> centres;
  size_t i = 0;
  while (i < tip.size()) {
    std::vector<Eigen::Vector3d> run{tip[i].p};
    size_t j = i + 1;
    for (; j < tip.size(); ++j) {
      run.push_back(tip[j].p);
      const Eigen::Vector3d m = Mean(run);
      bool ok = true;
      for (const auto& x : run) ok = ok && (x - m).norm() <= o.rest_radius_mm;
      if (!ok) {
        run.pop_back();
        break;
      }
    }
    const double duration_s = static_cast<double>(tip[j - 1].t_us - tip[i].t_us) * 1e-6;
    if (duration_s >= o.min_rest_s) {
      centres.push_back(Mean(run));
      i = j;
    } else {
      ++i;
    }
  }
  return centres;
}

}  // namespace

Result<RepeatabilityResult> MeasureRepeatability(const std::vector<TimedPoint>& tip,
                                                 const RepeatabilityOptions& options) {
  if (!(options.rest_radius_mm > 0) || !(options.min_rest_s > 0) ||
      !(options.cluster_radius_mm > 0) || options.min_touches < 2)
    return Fail("repeatability: radii and rest time must be > 0, min_touches >= 2");
  const std::vector<Eigen::Vector3d> rests = RestCentres(tip, options);
  // The touched point: the rest centre with most others near it.
  std::vector<Eigen::Vector3d> best;
  for (const auto& c : rests) {
    std::vector<Eigen::Vector3d> near;
    for (const auto& d : rests) {
      if ((d - c).norm() <= options.cluster_radius_mm) near.push_back(d);
    }
    if (near.size() > best.size()) best = std::move(near);
  }
  RepeatabilityResult r;
  r.rests = static_cast<int>(rests.size());
  r.touches = static_cast<int>(best.size());
  if (r.touches < options.min_touches) {
    return Fail("repeatability: found " + std::to_string(r.touches) + " touches of one point (of " +
                std::to_string(r.rests) + " rests of >= " + Fixed(options.min_rest_s, 1) + " s), " +
                std::to_string(options.min_touches) +
                " needed; touch the point, rest, lift, and repeat");
  }
  const Eigen::Vector3d mean = Mean(best);
  double sum2 = 0;
  for (const auto& c : best) {
    sum2 += (c - mean).squaredNorm();
    r.max_spread_mm = std::max(r.max_spread_mm, (c - mean).norm());
  }
  r.rms_spread_mm = std::sqrt(sum2 / static_cast<double>(best.size()));
  r.centres = std::move(best);
  return r;
}

double VerificationThresholds::LatencyBoundMs(std::optional<double> frame_period_ms) const {
  if (max_latency_p95_ms > 0) return max_latency_p95_ms;
  return frame_period_ms.value_or(assumed_frame_period_ms) + latency_allowance_ms;
}

Result<LatencyResult> SummariseLatency(const std::vector<int64_t>& latencies_us,
                                       const std::vector<int64_t>& server_latencies_us) {
  if (latencies_us.empty()) return Fail("latency: no pose latencies given");
  const auto to_ms = [](const std::vector<int64_t>& us) {
    std::vector<double> ms;
    for (int64_t l : us) ms.push_back(static_cast<double>(l) * 1e-3);
    return ms;
  };
  const auto mean = [](const std::vector<double>& v) {
    return std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
  };
  const std::vector<double> ms = to_ms(latencies_us);
  LatencyResult r;
  r.samples = static_cast<int>(ms.size());
  r.mean_ms = mean(ms);
  r.p95_ms = Quantile(ms, 0.95);
  r.max_ms = *std::max_element(ms.begin(), ms.end());
  if (!server_latencies_us.empty()) {
    const std::vector<double> server = to_ms(server_latencies_us);
    r.server_mean_ms = mean(server);
    r.server_p95_ms = Quantile(server, 0.95);
  }
  return r;
}

namespace {

template <typename T>
VerificationTest NotRun(const std::string& name, const Result<T>* given) {
  VerificationTest t;
  t.name = name;
  t.summary = given ? given->error().message : name + ": not run (no data)";
  return t;
}

VerificationTest JitterVerdict(const JitterResult& j, const VerificationThresholds& th) {
  VerificationTest t{"jitter", true, false, ""};
  const bool long_enough = j.duration_s >= th.min_jitter_duration_s;
  t.pass = j.rms_mm <= th.max_jitter_rms_mm && long_enough;
  t.summary = "jitter at rest: RMS " + Fixed(j.rms_mm) + " mm (max " + Fixed(j.max_mm) + ") over " +
              Fixed(j.duration_s, 1) + " s, " + std::to_string(j.samples) +
              " poses; threshold RMS <= " + Fixed(th.max_jitter_rms_mm) +
              " mm over >= " + Fixed(th.min_jitter_duration_s, 1) + " s";
  if (!long_enough) {
    // Say exactly what is missing: the tracked span, not the capture's length.
    t.summary += "; too short: the tool was tracked at rest for " + Fixed(j.duration_s, 1) +
                 " s, " + Fixed(th.min_jitter_duration_s - j.duration_s, 1) +
                 " s short: record the jitter test again, for longer";
  }
  return t;
}

VerificationTest LengthVerdict(const WandLengthResult& w, const VerificationThresholds& th) {
  VerificationTest t{"wand_length", true, false, ""};
  t.pass = std::abs(w.mean_error_mm) <= th.max_length_abs_mean_mm &&
           w.p95_abs_mm <= th.max_length_p95_mm;
  t.summary = "wand length error: mean " + Fixed(w.mean_error_mm) + " mm, SD " + Fixed(w.sd_mm) +
              ", p95 |error| " + Fixed(w.p95_abs_mm) + " mm over " + std::to_string(w.samples) +
              " samples; thresholds |mean| <= " + Fixed(th.max_length_abs_mean_mm) +
              " mm, p95 <= " + Fixed(th.max_length_p95_mm) + " mm";
  return t;
}

VerificationTest RepeatabilityVerdict(const RepeatabilityResult& r,
                                      const VerificationThresholds& th) {
  VerificationTest t{"repeatability", true, false, ""};
  t.pass = r.rms_spread_mm <= th.max_repeatability_mm && r.touches >= th.min_touches;
  t.summary = "repeatability: RMS spread " + Fixed(r.rms_spread_mm) + " mm (max " +
              Fixed(r.max_spread_mm) + ") over " + std::to_string(r.touches) +
              " touches; threshold <= " + Fixed(th.max_repeatability_mm) +
              " mm, >= " + std::to_string(th.min_touches) + " touches";
  return t;
}

VerificationTest LatencyVerdict(const LatencyResult& l, const VerificationThresholds& th) {
  VerificationTest t{"latency", true, false, ""};
  const double bound = th.LatencyBoundMs(l.frame_period_ms);
  t.pass = l.p95_ms <= bound;
  t.summary = "capture-to-pose latency: mean " + Fixed(l.mean_ms, 1) + " ms, p95 " +
              Fixed(l.p95_ms, 1) + " ms (max " + Fixed(l.max_ms, 1) + ") over " +
              std::to_string(l.samples) + " poses, from the agents' frame capture times to the " +
              "pose made on the server";
  if (l.server_p95_ms) {
    t.summary += "; the server's part (the instant's last frame read to the pose) p95 " +
                 Fixed(*l.server_p95_ms, 1) + " ms, the rest is the cameras' and the network's";
  }
  t.summary += "; threshold p95 <= " + Fixed(bound, 1) + " ms";
  if (th.max_latency_p95_ms <= 0) {
    t.summary += " (a " + Fixed(l.frame_period_ms.value_or(th.assumed_frame_period_ms), 1) +
                 " ms frame period" + (l.frame_period_ms ? "" : ", assumed") + " + " +
                 Fixed(th.latency_allowance_ms, 1) + " ms)";
  }
  return t;
}

}  // namespace

VerificationReport BuildVerificationReport(const VerificationThresholds& th,
                                           const Result<JitterResult>* jitter,
                                           const Result<WandLengthResult>* wand_length,
                                           const Result<RepeatabilityResult>* repeatability,
                                           const Result<LatencyResult>* latency) {
  VerificationReport r;
  r.thresholds = th;
  if (jitter && jitter->ok()) {
    r.jitter = **jitter;
    r.tests.push_back(JitterVerdict(**jitter, th));
  } else {
    r.tests.push_back(NotRun("jitter", jitter));
  }
  if (wand_length && wand_length->ok()) {
    r.wand_length = **wand_length;
    r.tests.push_back(LengthVerdict(**wand_length, th));
  } else {
    r.tests.push_back(NotRun("wand_length", wand_length));
  }
  if (repeatability && repeatability->ok()) {
    r.repeatability = **repeatability;
    r.tests.push_back(RepeatabilityVerdict(**repeatability, th));
  } else {
    r.tests.push_back(NotRun("repeatability", repeatability));
  }
  if (latency && latency->ok()) {
    r.latency = **latency;
    r.tests.push_back(LatencyVerdict(**latency, th));
  } else {
    r.tests.push_back(NotRun("latency", latency));
  }
  r.pass = std::all_of(r.tests.begin(), r.tests.end(),
                       [](const VerificationTest& t) { return t.run && t.pass; });
  return r;
}

nlohmann::json VerificationReportToJson(const VerificationReport& r) {
  using nlohmann::json;
  const VerificationThresholds& th = r.thresholds;
  json j = {{"pass", r.pass},
            {"thresholds",
             {{"max_jitter_rms_mm", th.max_jitter_rms_mm},
              {"min_jitter_duration_s", th.min_jitter_duration_s},
              {"max_length_abs_mean_mm", th.max_length_abs_mean_mm},
              {"max_length_p95_mm", th.max_length_p95_mm},
              {"max_repeatability_mm", th.max_repeatability_mm},
              {"min_touches", th.min_touches},
              // The bound in force (from the frame period unless fixed).
              {"max_latency_p95_ms",
               th.LatencyBoundMs(r.latency ? r.latency->frame_period_ms : std::nullopt)},
              {"latency_allowance_ms", th.latency_allowance_ms}}}};
  json tests = json::array();
  for (const auto& t : r.tests) {
    json one = {{"name", t.name}, {"run", t.run}, {"pass", t.pass}, {"summary", t.summary}};
    if (t.name == "jitter" && r.jitter) {
      one["rms_mm"] = r.jitter->rms_mm;
      one["max_mm"] = r.jitter->max_mm;
      one["duration_s"] = r.jitter->duration_s;
      one["samples"] = r.jitter->samples;
    } else if (t.name == "wand_length" && r.wand_length) {
      one["mean_error_mm"] = r.wand_length->mean_error_mm;
      one["sd_mm"] = r.wand_length->sd_mm;
      one["p95_abs_mm"] = r.wand_length->p95_abs_mm;
      one["max_abs_mm"] = r.wand_length->max_abs_mm;
      one["samples"] = r.wand_length->samples;
    } else if (t.name == "repeatability" && r.repeatability) {
      one["rms_spread_mm"] = r.repeatability->rms_spread_mm;
      one["max_spread_mm"] = r.repeatability->max_spread_mm;
      one["touches"] = r.repeatability->touches;
      one["rests"] = r.repeatability->rests;
    } else if (t.name == "latency" && r.latency) {
      one["mean_ms"] = r.latency->mean_ms;
      one["p95_ms"] = r.latency->p95_ms;
      one["max_ms"] = r.latency->max_ms;
      one["samples"] = r.latency->samples;
      if (r.latency->server_p95_ms) {
        one["server_mean_ms"] = *r.latency->server_mean_ms;
        one["server_p95_ms"] = *r.latency->server_p95_ms;
      }
      if (r.latency->frame_period_ms) one["frame_period_ms"] = *r.latency->frame_period_ms;
    }
    tests.push_back(std::move(one));
  }
  j["tests"] = std::move(tests);
  return j;
}

std::string EncodeVerificationReport(const VerificationReport& r) {
  return VerificationReportToJson(r).dump(2) + "\n";
}

Result<std::vector<TimedPoint>> TipPathFromRecording(const std::vector<core::FrameMessage>& frames,
                                                     const core::Calibration& calibration,
                                                     const core::ToolDefinition& tool,
                                                     const PivotOptions& options) {
  auto poses = ToolPosesFromRecording(frames, calibration, tool, options);
  if (!poses.ok()) return poses.error();
  std::vector<TimedPoint> out;
  for (const auto& p : *poses) out.push_back({p.t_us, p.world_from_tool * tool.tip_in_tool});
  return out;
}

Result<std::vector<double>> WandLengthsFromRecording(const std::vector<core::FrameMessage>& frames,
                                                     const core::Calibration& calibration,
                                                     const WandOptions& options) {
  std::set<std::string> seen;
  for (const auto& f : frames) {
    if (!calibration.Find(f.camera))
      return Fail("the recording has frames of camera '" + f.camera +
                  "', which is not in the calibration");
    seen.insert(f.camera);
  }
  if (seen.size() < 2)
    return Fail("the recording has frames of " + std::to_string(seen.size()) +
                " camera(s); the wand must be seen by at least 2");
  // PairWandSamples pairs against the first camera (alphabetical here).
  std::vector<std::string> names(seen.begin(), seen.end());
  auto samples = PairWandSamples(frames, names, options);
  if (!samples.ok()) return samples.error();
  std::vector<double> lengths;
  for (const auto& s : *samples) {
    std::array<std::vector<core::ViewObservation>, 2> views;
    for (const auto& [name, px] : s.pixels) {
      const core::Camera* cam = calibration.Find(name);
      for (int m = 0; m < 2; ++m) {
        auto ideal = cam->Undistort(px[static_cast<size_t>(m)]);
        if (ideal.ok()) views[static_cast<size_t>(m)].push_back({cam->ideal_projection(), *ideal});
      }
    }
    auto a = core::Triangulate(views[0]);
    auto b = core::Triangulate(views[1]);
    if (a && b) lengths.push_back((a->point_in_world - b->point_in_world).norm());
  }
  if (lengths.empty()) return Fail("no wand sample could be triangulated");
  return lengths;
}

}  // namespace station::calib
