// A tap on the tracking pipeline's frame sets: the pipeline thread offers a
// copy of every set, one reader thread (a re-solve job) takes them. Bounded:
// when the reader falls behind, the oldest sets are dropped, so the tracking
// thread never waits on it.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <mutex>
#include <vector>

#include "server/tracking/synchroniser.h"

namespace station::server::tracking {

class FrameSetTap {
 public:
  explicit FrameSetTap(size_t capacity = 512);

  // Thread-safe, never blocks for long. The set's frames carry their
  // camera's name in frame.camera (the pipeline fills it in).
  void Offer(FrameSet set);
  // Thread-safe: what was offered since the last Take, oldest first,
  // waiting up to `timeout` while there is none.
  std::vector<FrameSet> Take(std::chrono::milliseconds timeout);
  int64_t dropped() const;

 private:
  size_t capacity_;
  mutable std::mutex mutex_;
  std::condition_variable ready_;
  std::deque<FrameSet> sets_;
  int64_t dropped_ = 0;
};

}  // namespace station::server::tracking
