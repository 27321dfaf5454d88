// Retention: deletes the samples and events of sessions stopped more than N
// days ago, keeping the sessions and their metrics, once at start and then
// hourly on its own thread.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <functional>
#include <mutex>
#include <thread>

#include "core/result.h"
#include "server/sessions/session_store.h"

namespace station::server::sessions {

struct RetentionOptions {
  int retention_days = 0;  // 0: keep everything
  int64_t period_ms = 3600 * 1000;
  core::Status Validate() const;
};

// One pass: purges sessions stopped before now - days. Returns how many.
core::Result<int64_t> PurgeOldSamples(SessionStore& store, int retention_days, int64_t now_us);

// Thread-safe; runs PurgeOldSamples every period until destroyed. Does
// nothing when retention_days is 0.
class RetentionJob {
 public:
  RetentionJob(SessionStore& store, RetentionOptions options, std::function<int64_t()> clock_us);
  ~RetentionJob();
  RetentionJob(const RetentionJob&) = delete;
  RetentionJob& operator=(const RetentionJob&) = delete;

 private:
  void Run();
  SessionStore& store_;
  const RetentionOptions options_;
  const std::function<int64_t()> clock_us_;
  std::mutex mutex_;
  std::condition_variable wake_;
  bool stopping_ = false;
  std::thread thread_;
};

}  // namespace station::server::sessions
