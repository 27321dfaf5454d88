// Recording replay.
#include "server/replay.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <thread>

namespace station::server {

ReplaySummary Replay(const std::vector<core::FrameMessage>& frames, StationServer& server,
                     bool fast, const std::atomic<bool>& stop) {
  ReplaySummary summary;
  if (frames.empty()) return summary;
  const auto start = std::chrono::steady_clock::now();
  const int64_t t0 = frames.front().t_us;
  for (const auto& frame : frames) {
    if (stop.load()) break;
    if (!fast) {
      const int64_t offset_us = std::max<int64_t>(0, frame.t_us - t0);
      std::this_thread::sleep_until(start + std::chrono::microseconds(offset_us));
    }
    auto status = server.FeedFrame(frame);
    if (!status.ok()) {
      if (summary.rejected++ == 0) spdlog::warn("replay: {}", status.error().message);
      continue;
    }
    ++summary.frames;
  }
  server.EndFeed();
  return summary;
}

}  // namespace station::server
