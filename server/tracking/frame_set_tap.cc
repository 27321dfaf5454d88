// The bounded hand-over of frame sets between two threads.
#include "server/tracking/frame_set_tap.h"

#include <algorithm>
#include <utility>

namespace station::server::tracking {

FrameSetTap::FrameSetTap(size_t capacity) : capacity_(std::max<size_t>(capacity, 1)) {}

void FrameSetTap::Offer(FrameSet set) {
  {
    std::lock_guard lock(mutex_);
    if (sets_.size() >= capacity_) {
      sets_.pop_front();
      ++dropped_;
    }
    sets_.push_back(std::move(set));
  }
  ready_.notify_one();
}

std::vector<FrameSet> FrameSetTap::Take(std::chrono::milliseconds timeout) {
  std::unique_lock lock(mutex_);
  ready_.wait_for(lock, timeout, [this] { return !sets_.empty(); });
  std::vector<FrameSet> out(std::make_move_iterator(sets_.begin()),
                            std::make_move_iterator(sets_.end()));
  sets_.clear();
  return out;
}

int64_t FrameSetTap::dropped() const {
  std::lock_guard lock(mutex_);
  return dropped_;
}

}  // namespace station::server::tracking
