// Per-camera live residuals and the drift flag.
#include "server/tracking/drift_watch.h"

#include <algorithm>
#include <utility>

namespace station::server::tracking {
namespace {

double MedianOf(const std::deque<std::pair<int64_t, double>>& window) {
  std::vector<double> v;
  v.reserve(window.size());
  for (const auto& [t, r] : window) v.push_back(r);
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

}  // namespace

core::Status DriftWatchOptions::Validate() const {
  if (!(factor >= 1.0)) return core::Fail("drift factor must be >= 1");
  if (!(margin_px >= 0)) return core::Fail("drift margin must be >= 0 px");
  if (!(window_s > 0) || !(hold_s >= 0))
    return core::Fail("drift window must be > 0 s, hold >= 0 s");
  if (min_samples < 1) return core::Fail("drift min samples must be >= 1");
  return core::OkStatus();
}

double DriftThresholdPx(double calibration_rms_px, const DriftWatchOptions& options) {
  return std::max(options.factor * calibration_rms_px, calibration_rms_px + options.margin_px);
}

DriftWatch::DriftWatch(const std::vector<core::Camera>& cameras, DriftWatchOptions options)
    : tracks_(cameras.size()), options_(options) {
  for (const auto& c : cameras) {
    CameraDrift d;
    d.name = c.name();
    d.calibration_rms_px = c.rms_px();
    d.threshold_px = DriftThresholdPx(c.rms_px(), options);
    cameras_.push_back(d);
  }
}

void DriftWatch::Add(int64_t t_us, const std::vector<CameraResidual>& residuals) {
  const auto window_us = static_cast<int64_t>(options_.window_s * 1e6);
  const auto hold_us = static_cast<int64_t>(options_.hold_s * 1e6);
  for (size_t c = 0; c < tracks_.size() && c < residuals.size(); ++c) {
    if (residuals[c].views == 0) continue;
    Track& track = tracks_[c];
    track.window.emplace_back(t_us, residuals[c].rms_px);
    while (!track.window.empty() && track.window.front().first < t_us - window_us)
      track.window.pop_front();
    track.median_px = MedianOf(track.window);
    const bool above = static_cast<int>(track.window.size()) >= options_.min_samples &&
                       track.median_px > cameras_[c].threshold_px;
    if (!above) {
      track.above_since_us.reset();
      track.drifting = false;
      continue;
    }
    if (!track.above_since_us) track.above_since_us = t_us;
    track.drifting = t_us - *track.above_since_us >= hold_us;
  }
}

std::vector<CameraDrift> DriftWatch::State() const {
  std::vector<CameraDrift> state = cameras_;
  for (size_t c = 0; c < state.size(); ++c) {
    state[c].live_rms_px = tracks_[c].median_px;
    state[c].samples = static_cast<int>(tracks_[c].window.size());
    state[c].drifting = tracks_[c].drifting;
  }
  return state;
}

std::vector<size_t> DriftWatch::Drifting() const {
  std::vector<size_t> out;
  for (size_t c = 0; c < tracks_.size(); ++c)
    if (tracks_[c].drifting) out.push_back(c);
  return out;
}

}  // namespace station::server::tracking
