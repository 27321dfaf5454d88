// The batching writer thread of a recording session.
#include "server/sessions/sample_recorder.h"

#include <spdlog/spdlog.h>

#include <chrono>
#include <cmath>
#include <utility>

#include "core/check.h"

namespace station::server::sessions {

core::Status SampleRecorderOptions::Validate() const {
  if (flush_period_ms < 1 || flush_period_ms > 100) {
    return core::Fail("recorder: flush_period_ms must be in [1, 100]");
  }
  if (queue_capacity < 1) return core::Fail("recorder: queue_capacity must be >= 1");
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
  samples_.push_back(std::move(sample));
  return true;
}

void SampleRecorder::AddEvent(Event event) {
  std::lock_guard lock(mutex_);
  if (stopping_) return;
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

void SampleRecorder::RecordLost() {
  int64_t unrecorded = 0;
  {
    std::lock_guard lock(mutex_);
    unrecorded = stats_.samples_dropped - stats_.lost_recorded;
  }
  if (unrecorded <= 0) return;
  // Best effort: when the database is still away, the next batch retries.
  if (store_.AddSamplesLost(session_id_, unrecorded).ok()) {
    std::lock_guard lock(mutex_);
    stats_.lost_recorded += unrecorded;
  }
}

void SampleRecorder::Run() {
  const auto period = std::chrono::milliseconds(options_.flush_period_ms);
  std::vector<Sample> samples;
  std::vector<Event> events;
  auto next = std::chrono::steady_clock::now() + period;
  for (;;) {
    bool stopping = false;
    {
      std::unique_lock lock(mutex_);
      wake_.wait_until(lock, next, [&] { return stopping_; });
      stopping = stopping_;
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
        // One last try after a short pause (e.g. a reader's brief lock).
        std::this_thread::sleep_for(period);
        if (!WriteBatch(samples, events)) {
          std::lock_guard lock(mutex_);
          stats_.samples_dropped += static_cast<int64_t>(samples.size());
          samples.clear();
          events.clear();
          in_flight_ = 0;
        }
      }
    }
    // After a write (the database is likely there) and at the end.
    if (samples.empty()) RecordLost();
    if (stopping) return;
  }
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
