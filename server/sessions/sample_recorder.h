// SampleRecorder: takes a running session's pose samples and events from the
// tracking and I/O threads without blocking them, and writes them to the
// SessionStore on its own thread in small transactions, so that a crash
// loses at most the last flush period.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <thread>
#include <vector>

#include "core/result.h"
#include "server/sessions/session_store.h"

namespace station::server::sessions {

struct SampleRecorderOptions {
  // At most this long between a sample arriving and its commit (plus the
  // commit itself). 50 ms keeps a kill -9 loss well under 200 ms.
  int64_t flush_period_ms = 50;
  // Samples waiting for the writer; beyond this (a stalled disk) new samples
  // are dropped and counted rather than blocking the tracking thread. 8192
  // is over a minute at 120 Hz.
  size_t queue_capacity = 8192;
  // After RequestStop, how long the buffer waits for the database (an
  // outage) before what is left is given up and counted as lost.
  int64_t drain_timeout_ms = 10 * 60 * 1000;
  core::Status Validate() const;
};

struct SampleRecorderStats {
  int64_t samples_written = 0;
  int64_t events_written = 0;
  int64_t samples_dropped = 0;  // queue full or a batch that could not be written
  int64_t samples_invalid = 0;  // non-finite values: refused by Add, never queued
  int64_t batches = 0;
  int64_t write_errors = 0;
  int64_t max_commit_us = 0;  // slowest transaction
  // Samples waiting for the database now (the outage buffer in use).
  int64_t buffered = 0;
  // Of samples_dropped, how many are recorded on the session as
  // `samples_lost` (the rest wait for the database to come back).
  int64_t lost_recorded = 0;
};

// Thread-safe. One recorder per running session.
class SampleRecorder {
 public:
  // Starts the writer thread. Precondition: options.Validate() ok.
  SampleRecorder(SessionStore& store, int64_t session_id, SampleRecorderOptions options = {});
  ~SampleRecorder();  // Stop()s
  SampleRecorder(const SampleRecorder&) = delete;
  SampleRecorder& operator=(const SampleRecorder&) = delete;

  // Never blocks on the database. False (and counted) when the queue is
  // full or the recorder has stopped. A sample with a non-finite value is
  // refused and counted as invalid: the store would refuse its whole batch
  // on every retry.
  bool Add(Sample sample);
  // Events are rare and never dropped for a full queue.
  void AddEvent(Event event);
  // Writes everything queued, then ends the thread. Error if some samples
  // could not be written (the rest were). Idempotent. After RequestStop it
  // cuts the drain short (one more try, as without it).
  core::Status Stop();
  // The graceful stop of a session: takes no more samples, and keeps
  // writing the buffer (retrying through a database outage) until it is
  // stored or `drain_timeout_ms` has passed; then the thread ends. Returns
  // at once; WaitStopped tells when it is over.
  void RequestStop();
  // True once the writer thread has ended (within `timeout`).
  bool WaitStopped(std::chrono::milliseconds timeout);
  // Records the losses not yet on the session (samples_lost); true when
  // none is left to record. For after the thread ended.
  bool FlushLostCount();

  SampleRecorderStats stats() const;
  int64_t session_id() const { return session_id_; }

 private:
  void Run();
  // Writes a batch, retrying a failed one on the next period; returns false
  // when it gave up on it.
  bool WriteBatch(std::vector<Sample>& samples, std::vector<Event>& events);
  // Adds the dropped samples not yet on the session to its samples_lost;
  // true when none is left to record.
  bool RecordLost();
  // Gives up what a failed final batch holds (counted as dropped).
  void GiveUp(std::vector<Sample>& samples, std::vector<Event>& events);

  SessionStore& store_;
  const int64_t session_id_;
  const SampleRecorderOptions options_;
  std::mutex stop_mutex_;  // serialises Stop() callers around the join
  mutable std::mutex mutex_;
  std::condition_variable wake_;
  std::vector<Sample> samples_;
  std::vector<Event> events_;
  bool stopping_ = false;
  bool hurry_ = false;     // Stop(): no drain, one more try
  bool finished_ = false;  // the writer thread ended
  std::condition_variable finished_cv_;
  bool stopped_ = false;
  SampleRecorderStats stats_;
  int64_t next_seq_ = 0;        // the last sample's Sample::seq
  int64_t next_event_seq_ = 0;  // the last event's Event::seq
  size_t in_flight_ = 0;        // samples taken by the writer thread, not yet written
  std::string last_error_;
  std::thread thread_;
};

}  // namespace station::server::sessions
