// Tests of the bounded work queue: runs off the caller, refuses when full.
#include "server/net/bounded_queue.h"

#include <gtest/gtest.h>

#include <atomic>
#include <future>
#include <thread>

namespace station::server::net {
namespace {

TEST(BoundedQueue, RunsTasksOnItsOwnThreadAndRefusesWhenFull) {
  BoundedQueue queue(/*threads=*/1, /*capacity=*/2);
  std::promise<void> release;
  std::shared_future<void> released = release.get_future().share();
  std::promise<std::thread::id> started;
  queue.Submit([&](bool accepted) {
    EXPECT_TRUE(accepted);
    started.set_value(std::this_thread::get_id());
    released.wait();
  });
  // The first task holds the only thread.
  EXPECT_NE(started.get_future().get(), std::this_thread::get_id());
  std::atomic<int> ran{0}, refused{0};
  auto count = [&](bool accepted) { (accepted ? ran : refused).fetch_add(1); };
  for (int i = 0; i < 5; ++i) queue.Submit(count);
  EXPECT_EQ(refused.load(), 3);  // two wait, three are refused at once
  EXPECT_EQ(queue.waiting(), 2u);
  release.set_value();
  queue.Stop();
  EXPECT_EQ(ran.load() + refused.load(), 5);
  // Stopped: everything is refused.
  bool accepted_after_stop = true;
  queue.Submit([&](bool accepted) { accepted_after_stop = accepted; });
  EXPECT_FALSE(accepted_after_stop);
}

TEST(BoundedQueue, StopRefusesWhatWaits) {
  BoundedQueue queue(1, 4);
  std::promise<void> release, started;
  std::shared_future<void> released = release.get_future().share();
  queue.Submit([&](bool) {
    started.set_value();
    released.wait();
  });
  started.get_future().wait();
  std::atomic<int> refused{0};
  for (int i = 0; i < 3; ++i) queue.Submit([&](bool accepted) { refused += accepted ? 0 : 1; });
  std::thread stopper([&] { queue.Stop(); });
  while (queue.waiting() > 0) std::this_thread::yield();  // Stop took them
  release.set_value();
  stopper.join();
  EXPECT_EQ(refused.load(), 3);
}

}  // namespace
}  // namespace station::server::net
