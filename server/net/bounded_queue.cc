// The bounded work queue's threads.
#include "server/net/bounded_queue.h"

#include <utility>

#include "core/check.h"

namespace station::server::net {

BoundedQueue::BoundedQueue(size_t threads, size_t capacity) : capacity_(capacity) {
  STATION_CHECK(threads >= 1, "bounded queue: needs at least one thread");
  for (size_t i = 0; i < threads; ++i) threads_.emplace_back([this] { Run(); });
}

BoundedQueue::~BoundedQueue() { Stop(); }

void BoundedQueue::Submit(Task task) {
  {
    std::lock_guard lock(mutex_);
    if (!stopping_ && tasks_.size() < capacity_) {
      tasks_.push_back(std::move(task));
      wake_.notify_one();
      return;
    }
  }
  task(false);  // outside the lock: it may answer a request
}

void BoundedQueue::Stop() {
  std::deque<Task> refused;
  {
    std::lock_guard lock(mutex_);
    if (stopping_ && threads_.empty()) return;
    stopping_ = true;
    refused.swap(tasks_);
  }
  wake_.notify_all();
  for (auto& task : refused) task(false);
  for (auto& t : threads_) t.join();
  std::lock_guard lock(mutex_);
  threads_.clear();
}

size_t BoundedQueue::waiting() const {
  std::lock_guard lock(mutex_);
  return tasks_.size();
}

void BoundedQueue::Run() {
  for (;;) {
    Task task;
    {
      std::unique_lock lock(mutex_);
      wake_.wait(lock, [this] { return stopping_ || !tasks_.empty(); });
      if (tasks_.empty()) return;  // stopping
      task = std::move(tasks_.front());
      tasks_.pop_front();
    }
    task(true);
  }
}

}  // namespace station::server::net
