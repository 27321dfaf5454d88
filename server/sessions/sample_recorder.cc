// The batching writer thread of a recording session.
#include "server/sessions/sample_recorder.h"

#include <spdlog/spdlog.h>

#include <chrono>
#include <cmath>
#include <optional>
#include <utility>

#include "core/check.h"

namespace station::server::sessions {

core::Status SampleRecorderOptions::Validate() const {
  if (flush_period_ms < 1 || flush_period_ms > 100) {
    return core::Fail("recorder: flush_period_ms must be in [1, 100]");
  }
  if (queue_capacity < 1) return core::Fail("recorder: queue_capacity must be >= 1");
  if (drain_timeout_ms < 0) return core::Fail("recorder: drain_timeout_ms must be >= 0");
  return core::OkStatus();
}

SampleRecorder::SampleRecorder(SessionStore& store, int64_t session_id,
                               SampleRecorderOptions options)
    : store_(store), session_id_(session_id), options_(options) {
  STATION_CHECK(options_.Validate().ok(), "invalid SampleRecorderOptions");
  samples_.reserve(256);
  thread_ = std::thread([this] { Run(); });
}

SampleRecorder::~SampleRecorder() { (void)Stop(); }

bool SampleRecorder::Add(Sample sample) {
  std::lock_guard lock(mutex_);
  if (stopping_) return false;  // late poses after Stop() are not losses
  if (!sample.AllFinite()) {
    if (stats_.samples_invalid++ == 0)
      spdlog::warn("session {}: a sample with non-finite values was dropped", session_id_);
    return false;
  }
  if (samples_.size() >= options_.queue_capacity) {
    ++stats_.samples_dropped;
    return false;
  }
  // Numbered as accepted: a batch sent again after a commit whose answer
  // was lost is then recognised by the store and not stored twice.
  sample.seq = ++next_seq_;
  samples_.push_back(std::move(sample));
  return true;
}

void SampleRecorder::AddEvent(Event event) {
  std::lock_guard lock(mutex_);
  if (stopping_) return;
  event.seq = ++next_event_seq_;
  events_.push_back(std::move(event));
}

bool SampleRecorder::WriteBatch(std::vector<Sample>& samples, std::vector<Event>& events) {
  const auto t0 = std::chrono::steady_clock::now();
  const core::Status status = store_.Append(session_id_, samples, events);
  const auto commit_us =
      std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::steady_clock::now() - t0)
          .count();
  std::lock_guard lock(mutex_);
  stats_.max_commit_us = std::max<int64_t>(stats_.max_commit_us, commit_us);
  if (status.ok()) {
    ++stats_.batches;
    stats_.samples_written += static_cast<int64_t>(samples.size());
    stats_.events_written += static_cast<int64_t>(events.size());
    samples.clear();
    events.clear();
    in_flight_ = 0;
    return true;
  }
  ++stats_.write_errors;
  if (last_error_ != status.error().message) {
    // Logged once per distinct error, not once per period.
    spdlog::error("session {}: cannot write samples: {}", session_id_, status.error().message);
    last_error_ = status.error().message;
  }
  return false;
}

bool SampleRecorder::RecordLost() {
  int64_t unrecorded = 0;
  {
    std::lock_guard lock(mutex_);
    unrecorded = stats_.samples_dropped - stats_.lost_recorded;
  }
  if (unrecorded <= 0) return true;
  // Best effort: when the database is still away, the next batch retries.
  if (!store_.AddSamplesLost(session_id_, unrecorded).ok()) return false;
  std::lock_guard lock(mutex_);
  stats_.lost_recorded += unrecorded;
  return stats_.samples_dropped == stats_.lost_recorded;
}

bool SampleRecorder::FlushLostCount() { return RecordLost(); }

void SampleRecorder::GiveUp(std::vector<Sample>& samples, std::vector<Event>& events) {
  std::lock_guard lock(mutex_);
  stats_.samples_dropped += static_cast<int64_t>(samples.size());
  samples.clear();
  events.clear();
  in_flight_ = 0;
}

void SampleRecorder::Run() {
  const auto period = std::chrono::milliseconds(options_.flush_period_ms);
  std::vector<Sample> samples;
  std::vector<Event> events;
  auto next = std::chrono::steady_clock::now() + period;
  std::optional<std::chrono::steady_clock::time_point> drain_until;
  for (;;) {
    bool stopping = false, hurry = false;
    {
      std::unique_lock lock(mutex_);
      // Once draining, it still waits a period between tries.
      wake_.wait_until(lock, next, [&] { return hurry_ || (stopping_ && !drain_until); });
      stopping = stopping_;
      hurry = hurry_;
      if (stopping && !drain_until) {
        drain_until =
            std::chrono::steady_clock::now() + std::chrono::milliseconds(options_.drain_timeout_ms);
      }
      // Keep what a failed batch left, in order, ahead of the new arrivals;
      // past the capacity the oldest pending samples are given up.
      samples.insert(samples.end(), std::make_move_iterator(samples_.begin()),
                     std::make_move_iterator(samples_.end()));
      events.insert(events.end(), std::make_move_iterator(events_.begin()),
                    std::make_move_iterator(events_.end()));
      samples_.clear();
      events_.clear();
      if (samples.size() > options_.queue_capacity) {
        const size_t excess = samples.size() - options_.queue_capacity;
        stats_.samples_dropped += static_cast<int64_t>(excess);
        samples.erase(samples.begin(), samples.begin() + static_cast<std::ptrdiff_t>(excess));
      }
      in_flight_ = samples.size();
    }
    next = std::chrono::steady_clock::now() + period;
    if (!samples.empty() || !events.empty()) {
      const bool written = WriteBatch(samples, events);
      if (!written && stopping) {
        // Draining (RequestStop): the database may come back; retry.
        if (!hurry && std::chrono::steady_clock::now() < *drain_until) continue;
        // One last try after a short pause (e.g. a reader's brief lock).
        std::this_thread::sleep_for(period);
        if (!WriteBatch(samples, events)) GiveUp(samples, events);
      }
    }
    // After a write (the database is likely there) and at the end.
    if (samples.empty()) RecordLost();
    if (stopping) break;
  }
  std::lock_guard lock(mutex_);
  finished_ = true;
  finished_cv_.notify_all();
}

void SampleRecorder::RequestStop() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  wake_.notify_all();
}

bool SampleRecorder::WaitStopped(std::chrono::milliseconds timeout) {
  std::unique_lock lock(mutex_);
  return finished_cv_.wait_for(lock, timeout, [&] { return finished_; });
}

core::Status SampleRecorder::Stop() {
  std::lock_guard stop_lock(stop_mutex_);
  {
    std::lock_guard lock(mutex_);
    if (stopped_) {
      return stats_.samples_dropped > 0
                 ? core::Status(core::Fail(std::to_string(stats_.samples_dropped) +
                                           " samples could not be recorded"))
                 : core::OkStatus();
    }
    stopping_ = true;
    hurry_ = true;
  }
  wake_.notify_all();
  if (thread_.joinable()) thread_.join();
  std::lock_guard lock(mutex_);
  stopped_ = true;
  if (stats_.samples_dropped > 0) {
    return core::Fail(std::to_string(stats_.samples_dropped) + " samples could not be recorded" +
                      (last_error_.empty() ? "" : ": " + last_error_));
  }
  return core::OkStatus();
}

SampleRecorderStats SampleRecorder::stats() const {
  std::lock_guard lock(mutex_);
  SampleRecorderStats out = stats_;
  out.buffered = static_cast<int64_t>(samples_.size() + in_flight_);
  return out;
}

}  // namespace station::server::sessions
