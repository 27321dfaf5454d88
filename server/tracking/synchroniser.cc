// Capture-time grouping of camera frames.
#include "server/tracking/synchroniser.h"

#include <algorithm>
#include <climits>
#include <cmath>
#include <cstdlib>
#include <string>

namespace station::server::tracking {

core::Status SynchroniserOptions::Validate() const {
  if (window_us < 0) return core::Fail("sync window must be >= 0 us");
  if (window_us == 0 && !(fps > 0 && fps <= 10000)) {
    return core::Fail("sync: fps must be in (0, 10000] when the window is derived from it");
  }
  if (max_wait_us < 0) return core::Fail("sync max wait must be >= 0 us");
  if (arrival_slack_us < 0) return core::Fail("sync arrival slack must be >= 0 us");
  if (live_timeout_us <= 0) return core::Fail("sync live timeout must be > 0 us");
  if (max_pending_sets == 0) return core::Fail("sync max pending sets must be > 0");
  if (max_clock_jump_us <= 0) return core::Fail("sync max clock jump must be > 0 us");
  return core::OkStatus();
}

int64_t SynchroniserOptions::EffectiveWindowUs() const {
  if (window_us > 0) return window_us;
  return static_cast<int64_t>(std::llround(0.5e6 / fps));
}

int64_t SynchroniserOptions::EffectiveMaxWaitUs() const {
  if (max_wait_us > 0) return max_wait_us;
  return Synchroniser::MaxWaitForWindowUs(EffectiveWindowUs());
}

int64_t Synchroniser::MaxWaitForWindowUs(int64_t window_us) {
  // Two windows, but never less than 50 ms: agents' frames of one instant can
  // arrive that far apart (Wi-Fi, a busy host), and a set closed early loses
  // the camera. Used only until a camera's own arrival delay is known.
  return std::max<int64_t>(2 * window_us, 50'000);
}

int64_t Synchroniser::Rate::PeriodUs() const {
  if (count < 3) return 0;  // too few to tell a period from a drop
  // The lower third, not the median: an agent that drops most frames (a
  // loaded host: 2 of 3) has mostly doubled intervals, and a period read
  // from those would widen the window until it paired consecutive
  // captures. Two intervals cut short (timestamp jitter) do not shrink it.
  int64_t sorted[kIntervals];
  std::copy(intervals, intervals + count, sorted);
  const size_t k = (count - 1) / 3;
  std::nth_element(sorted, sorted + k, sorted + count);
  return sorted[k];
}

void Synchroniser::Arrival::Update() {
  if (count < kMinDelays) return;
  high_us = *std::max_element(delays, delays + count);
  spread_us = high_us - *std::min_element(delays, delays + count);
}

bool Synchroniser::Pending::Has(size_t camera) const {
  return std::any_of(frames.begin(), frames.end(),
                     [camera](const TimedFrame& f) { return f.camera_index == camera; });
}

Synchroniser::Synchroniser(size_t num_cameras, SynchroniserOptions options)
    : num_cameras_(num_cameras),
      options_(options),
      window_us_(options.EffectiveWindowUs()),
      max_wait_us_(options.EffectiveMaxWaitUs()),
      last_receipt_us_(num_cameras, INT64_MIN),
      latest_t_us_(num_cameras, INT64_MIN),
      rates_(num_cameras),
      arrivals_(num_cameras) {}

std::vector<FrameSet> Synchroniser::Add(TimedFrame frame, int64_t now_us) {
  STATION_CHECK(frame.camera_index < num_cameras_, "synchroniser: camera index out of range");
  std::vector<FrameSet> out;
  const size_t cam = frame.camera_index;
  const int64_t t = frame.frame.t_us;
  last_receipt_us_[cam] = frame.receipt_us;
  RecoverFromJump(cam, t);
  // Late frames count too: a slow camera is waited for longer from now on.
  NoteArrival(cam, frame.receipt_us - t);
  NoteCaptureTime(cam, t);
  latest_t_us_[cam] = std::max(latest_t_us_[cam], t);
  UpdateWindow(now_us);

  // Its instant is gone already: joining it would reorder poses in time.
  if (emitted_any_ && t <= last_emitted_t_us_ + window_us_) {
    ++stats_.late_frames;
    EmitReady(now_us, out);
    return out;
  }
  // The closest pending instant within the window; a new one otherwise.
  Pending* best = nullptr;
  int64_t best_dt = INT64_MAX;
  bool duplicate = false;
  for (auto& p : pending_) {
    const int64_t dt = std::abs(p.anchor_t_us - t);
    if (dt > window_us_) continue;
    if (p.Has(cam)) {
      duplicate = true;
      continue;
    }
    if (dt < best_dt) {
      best_dt = dt;
      best = &p;
    }
  }
  if (best != nullptr) {
    best->frames.push_back(std::move(frame));
  } else if (duplicate) {
    ++stats_.duplicate_frames;
  } else {
    Pending p{t, frame.receipt_us, {}};
    p.frames.push_back(std::move(frame));
    auto pos = std::upper_bound(pending_.begin(), pending_.end(), t,
                                [](int64_t v, const Pending& q) { return v < q.anchor_t_us; });
    pending_.insert(pos, std::move(p));
  }
  EmitReady(now_us, out);
  return out;
}

std::vector<FrameSet> Synchroniser::Poll(int64_t now_us) {
  std::vector<FrameSet> out;
  EmitReady(now_us, out);
  return out;
}

std::vector<FrameSet> Synchroniser::Flush() {
  std::vector<FrameSet> out;
  while (!pending_.empty()) {
    Pending p = std::move(pending_.front());
    pending_.pop_front();
    out.push_back(Close(std::move(p)));
  }
  return out;
}

void Synchroniser::MarkLive(size_t camera_index, int64_t now_us, double fps) {
  STATION_CHECK(camera_index < num_cameras_, "synchroniser: camera index out of range");
  last_receipt_us_[camera_index] = now_us;
  // A (re)connected agent may run at another rate: start measuring afresh.
  Rate& rate = rates_[camera_index];
  rate = Rate{};
  if (fps > 0 && fps <= 10000) rate.announced_period_us = std::llround(1e6 / fps);
  latest_t_us_[camera_index] = INT64_MIN;
  arrivals_[camera_index] = Arrival{};
  UpdateWindow(now_us);
}

int64_t Synchroniser::FramePeriodUs(size_t camera_index) const {
  STATION_CHECK(camera_index < num_cameras_, "synchroniser: camera index out of range");
  const Rate& rate = rates_[camera_index];
  if (rate.measured_period_us > 0) return rate.measured_period_us;
  if (rate.announced_period_us > 0) return rate.announced_period_us;
  return std::llround(1e6 / options_.fps);
}

void Synchroniser::NoteCaptureTime(size_t camera, int64_t t_us) {
  const int64_t previous = latest_t_us_[camera];
  if (previous == INT64_MIN || t_us <= previous) return;
  const int64_t interval = t_us - previous;
  if (interval > 1'000'000) return;  // a pause, not a frame period
  Rate& rate = rates_[camera];
  rate.intervals[rate.next] = interval;
  rate.next = (rate.next + 1) % Rate::kIntervals;
  rate.count = std::min(rate.count + 1, Rate::kIntervals);
  rate.measured_period_us = rate.PeriodUs();
}

void Synchroniser::NoteArrival(size_t camera, int64_t delay_us) {
  Arrival& a = arrivals_[camera];
  a.delays[a.next] = delay_us;
  a.next = (a.next + 1) % Arrival::kDelays;
  a.count = std::min(a.count + 1, Arrival::kDelays);
  a.Update();
}

std::optional<int64_t> Synchroniser::ArrivalDelayUs(size_t camera_index) const {
  STATION_CHECK(camera_index < num_cameras_, "synchroniser: camera index out of range");
  const Arrival& a = arrivals_[camera_index];
  if (a.count < Arrival::kMinDelays) return std::nullopt;
  return a.high_us;
}

void Synchroniser::RecoverFromJump(size_t camera, int64_t t_us) {
  const int64_t jump = options_.max_clock_jump_us;
  // Compared without overflow: capture times are bounded by the protocol.
  if (latest_t_us_[camera] != INT64_MIN && t_us < latest_t_us_[camera] - jump) {
    // This camera's clock went back: its newest time says nothing any more.
    latest_t_us_[camera] = INT64_MIN;
    rates_[camera] = Rate{rates_[camera].announced_period_us};
    arrivals_[camera] = Arrival{};
  }
  if (!emitted_any_ || t_us >= last_emitted_t_us_ - jump) return;
  ++stats_.clock_jumps;
  emitted_any_ = false;
  last_emitted_t_us_ = 0;
  // Sets still waiting beyond the jump belong to the wrong clock.
  while (!pending_.empty() && pending_.back().anchor_t_us > t_us + jump) pending_.pop_back();
}

void Synchroniser::UpdateWindow(int64_t now_us) {
  if (options_.window_us > 0) return;  // fixed by the operator
  int64_t fastest = INT64_MAX;
  for (size_t c = 0; c < num_cameras_; ++c) {
    if (Live(c, now_us)) fastest = std::min(fastest, FramePeriodUs(c));
  }
  if (fastest == INT64_MAX) return;  // nobody live: keep the last window
  window_us_ = std::max<int64_t>(fastest / 2, 50);
  if (options_.max_wait_us == 0) max_wait_us_ = MaxWaitForWindowUs(window_us_);
}

bool Synchroniser::Live(size_t camera, int64_t now_us) const {
  return last_receipt_us_[camera] != INT64_MIN &&
         now_us - last_receipt_us_[camera] <= options_.live_timeout_us;
}

void Synchroniser::MarkLost(size_t camera_index) {
  STATION_CHECK(camera_index < num_cameras_, "synchroniser: camera index out of range");
  last_receipt_us_[camera_index] = INT64_MIN;
}

int64_t Synchroniser::NextDeadlineUs() const {
  // Cameras' liveness is judged at the set's own give-up times: a camera
  // that times out before then only makes the set ready earlier, which the
  // pipeline's next frame or poll sees.
  int64_t deadline = INT64_MAX;
  for (const auto& p : pending_) {
    int64_t ready_at = p.first_receipt_us;
    for (size_t c = 0; c < num_cameras_; ++c) {
      if (p.Has(c) || !Live(c, p.first_receipt_us)) continue;
      if (latest_t_us_[c] > p.anchor_t_us + window_us_) continue;
      ready_at = std::max(ready_at, GiveUpUs(p, c));
    }
    deadline = std::min(deadline, ready_at);
  }
  return deadline;
}

int64_t Synchroniser::GiveUpUs(const Pending& p, size_t camera) const {
  const int64_t blind = p.first_receipt_us + max_wait_us_;
  const Arrival& a = arrivals_[camera];
  if (a.count < Arrival::kMinDelays) return blind;
  // Its frame of the instant: captured on its own grid (the nearest slot
  // to the anchor, within the window; genlocked cameras: the anchor) and
  // as late as its recent frames were.
  int64_t capture = p.anchor_t_us + window_us_;
  if (latest_t_us_[camera] != INT64_MIN) {
    const int64_t period = FramePeriodUs(camera);
    const int64_t slots = static_cast<int64_t>(std::llround(
        static_cast<double>(p.anchor_t_us - latest_t_us_[camera]) / static_cast<double>(period)));
    capture = std::clamp(latest_t_us_[camera] + slots * period, p.anchor_t_us - window_us_,
                         p.anchor_t_us + window_us_);
  }
  // Never before the slack after the set's first frame: when every frame
  // comes later than its camera's recent ones did (the capture clock's
  // offset moved, a network stall), the others still join the first.
  // The slack grows with how much the camera's delays vary (a loaded agent:
  // tens of ms), so the tail of its delays is not refused as late.
  const int64_t slack = std::max(options_.arrival_slack_us, a.spread_us / 4);
  const int64_t expected = std::max(capture + a.high_us, p.first_receipt_us) + slack;
  // Bounded by the receipt of the set's first frame (a capture clock that
  // jumped says nothing about when a frame comes): the camera's whole delay
  // after it, at least the blind wait.
  const int64_t bound = p.first_receipt_us + std::max(max_wait_us_, window_us_ + a.high_us + slack);
  return std::min(expected, bound);
}

bool Synchroniser::MayContribute(const Pending& p, size_t camera, int64_t now_us) const {
  if (p.Has(camera) || !Live(camera, now_us)) return false;
  // Frames of one camera arrive in capture order, so a newer frame beyond the
  // window means this camera has nothing for the instant.
  if (latest_t_us_[camera] > p.anchor_t_us + window_us_) return false;
  return now_us < GiveUpUs(p, camera);
}

bool Synchroniser::Ready(const Pending& p, int64_t now_us) const {
  for (size_t c = 0; c < num_cameras_; ++c) {
    if (MayContribute(p, c, now_us)) return false;
  }
  return true;
}

void Synchroniser::EmitReady(int64_t now_us, std::vector<FrameSet>& out) {
  // Readiness is monotone in time order for complete sets; a stuck older set
  // is still bounded by its deadline and by max_pending_sets.
  while (!pending_.empty() &&
         (Ready(pending_.front(), now_us) || pending_.size() > options_.max_pending_sets)) {
    Pending p = std::move(pending_.front());
    pending_.pop_front();
    for (size_t c = 0; c < num_cameras_; ++c) {
      if (!p.Has(c) && Live(c, now_us) && latest_t_us_[c] <= p.anchor_t_us + window_us_) {
        ++stats_.timed_out_sets;  // waited for c in vain
        break;
      }
    }
    out.push_back(Close(std::move(p)));
  }
}

FrameSet Synchroniser::Close(Pending p) {
  FrameSet set;
  int64_t sum_dt = 0;
  for (const auto& f : p.frames) {
    sum_dt += f.frame.t_us - p.anchor_t_us;
    set.last_receipt_us = std::max(set.last_receipt_us, f.receipt_us);
  }
  set.t_us = p.anchor_t_us + sum_dt / static_cast<int64_t>(p.frames.size());
  std::sort(p.frames.begin(), p.frames.end(), [](const TimedFrame& a, const TimedFrame& b) {
    return a.camera_index < b.camera_index;
  });
  set.frames = std::move(p.frames);
  ++stats_.sets_emitted;
  if (set.frames.size() < num_cameras_) ++stats_.incomplete_sets;
  emitted_any_ = true;
  last_emitted_t_us_ = std::max(last_emitted_t_us_, p.anchor_t_us);
  return set;
}

}  // namespace station::server::tracking
