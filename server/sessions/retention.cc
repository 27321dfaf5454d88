// The retention pass and its hourly thread.
#include "server/sessions/retention.h"

#include <spdlog/spdlog.h>

#include <chrono>

namespace station::server::sessions {

core::Status RetentionOptions::Validate() const {
  if (retention_days < 0) return core::Fail("retention days must be >= 0 (0: keep everything)");
  if (period_ms < 1) return core::Fail("retention period_ms must be >= 1");
  return core::OkStatus();
}

core::Result<int64_t> PurgeOldSamples(SessionStore& store, int retention_days, int64_t now_us) {
  constexpr int64_t kDayUs = int64_t{86400} * 1000 * 1000;
  return store.PurgeSamples(now_us - retention_days * kDayUs, now_us);
}

RetentionJob::RetentionJob(SessionStore& store, RetentionOptions options,
                           std::function<int64_t()> clock_us)
    : store_(store), options_(options), clock_us_(std::move(clock_us)) {
  if (options_.retention_days > 0) thread_ = std::thread([this] { Run(); });
}

RetentionJob::~RetentionJob() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  wake_.notify_all();
  if (thread_.joinable()) thread_.join();
}

void RetentionJob::Run() {
  for (;;) {
    auto purged = PurgeOldSamples(store_, options_.retention_days, clock_us_());
    if (!purged.ok()) {
      spdlog::warn("retention: {}", purged.error().message);
    } else if (*purged > 0) {
      spdlog::info("retention: deleted the samples of {} sessions older than {} days", *purged,
                   options_.retention_days);
    }
    std::unique_lock lock(mutex_);
    if (wake_.wait_for(lock, std::chrono::milliseconds(options_.period_ms),
                       [this] { return stopping_; })) {
      return;
    }
  }
}

}  // namespace station::server::sessions
