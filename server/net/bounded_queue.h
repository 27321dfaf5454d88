// A bounded work queue with its own threads, for heavy handlers (C-arm
// renders) that must neither run on the pool serving logins nor pile up.
#pragma once

#include <condition_variable>
#include <cstddef>
#include <deque>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace station::server::net {

// Thread-safe.
class BoundedQueue {
 public:
  // A task learns whether it runs (true, on a queue thread) or was refused
  // (false, at once on the caller's thread: the queue was full or stopped).
  using Task = std::function<void(bool accepted)>;

  // Precondition: threads >= 1. `capacity`: tasks waiting beyond those
  // running.
  BoundedQueue(size_t threads, size_t capacity);
  ~BoundedQueue();  // Stop()s
  BoundedQueue(const BoundedQueue&) = delete;
  BoundedQueue& operator=(const BoundedQueue&) = delete;

  void Submit(Task task);
  // Refuses what still waits (each called with false), lets the running
  // tasks finish, joins the threads. Idempotent.
  void Stop();
  size_t waiting() const;

 private:
  void Run();
  const size_t capacity_;
  mutable std::mutex mutex_;
  std::condition_variable wake_;
  std::deque<Task> tasks_;
  bool stopping_ = false;
  std::vector<std::thread> threads_;
};

}  // namespace station::server::net
