// The job runner with plain work functions: states, progress, errors,
// cancel at a progress line, one job at a time, bounded memory.
#include "server/setup/calibration_jobs.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <future>
#include <map>
#include <mutex>
#include <thread>

namespace station::server::setup {
namespace {

using nlohmann::json;
using ::testing::HasSubstr;

JobOutput Output(double value) {
  JobOutput out;
  out.result = {{"value", value}};
  out.card.command = "wand";
  out.card.summary = {"line"};
  out.output_name = "calibration.json";
  return out;
}

class RunnerTest : public ::testing::Test {
 protected:
  RunnerTest()
      : runner_([this](const json& job) {
          std::lock_guard lock(mutex_);
          events_.push_back(job);
        }) {}
  json Run(JobWork work, const std::string& kind = "wand") {
    auto id = runner_.Submit(kind, {{"capture", "c-1"}}, std::move(work));
    STATION_CHECK(id.ok(), "submit");
    runner_.WaitIdle();
    return *runner_.JobJson(*id);
  }
  // The job's last event is sent after WaitIdle returns (the runner is free
  // before anyone hears the job ended): waits for `n` events (5 s at most).
  void WaitForEvents(size_t n) {
    for (int i = 0; i < 500; ++i) {
      {
        std::lock_guard lock(mutex_);
        if (events_.size() >= n) return;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
  }
  std::mutex mutex_;
  std::vector<json> events_;
  JobRunner runner_;
};

TEST_F(RunnerTest, DoneJobHasProgressResultAndCard) {
  const json job = Run([](JobContext& c) -> core::Result<JobOutput> {
    c.Progress("one");
    c.Progress("two");
    return Output(4.0);
  });
  EXPECT_EQ(job["job"], "job-1");
  EXPECT_EQ(job["kind"], "wand");
  EXPECT_EQ(job["capture"], "c-1");
  EXPECT_EQ(job["state"], "done");
  EXPECT_EQ(job["progress"], json({"one", "two"}));
  EXPECT_TRUE(job["error"].is_null());
  EXPECT_EQ(job["result"]["value"], 4.0);
  EXPECT_EQ(job["card"]["card_version"], 1);
  EXPECT_EQ(job["card"]["summary"], json({"line"}));
  auto finished = runner_.Output("job-1");
  ASSERT_TRUE(finished.ok());
  EXPECT_EQ(finished->output->output_name, "calibration.json");
  runner_.MarkAccepted("job-1", "wand-x");
  EXPECT_EQ((*runner_.JobJson("job-1"))["accepted_entry"], "wand-x");
  // Events: submitted, running, each line, done, accepted. The accept's
  // comes from this thread and "done" from the worker, so they may arrive
  // in either order: the newest by revision is the accepted job.
  WaitForEvents(6);
  std::lock_guard lock(mutex_);
  ASSERT_EQ(events_.size(), 6u);
  const auto newest =
      std::max_element(events_.begin(), events_.end(), [](const json& a, const json& b) {
        return a["revision"].get<int64_t>() < b["revision"].get<int64_t>();
      });
  EXPECT_EQ((*newest)["accepted_entry"], "wand-x");
  EXPECT_EQ((*newest)["state"], "done");
  EXPECT_EQ(*newest, *runner_.JobJson("job-1"));
}

// Each change of a job counts in its revision, so a client that hears two
// events out of order (two threads notify without a lock) keeps the newer;
// two events of one revision say the same (the submitter's may already
// show the job running).
TEST_F(RunnerTest, EveryEventOfAJobHasItsOwnRevision) {
  Run([](JobContext& c) -> core::Result<JobOutput> {
    c.Progress("one");
    return Output(1.0);
  });
  runner_.MarkAccepted("job-1", "wand-y");
  WaitForEvents(5);
  std::lock_guard lock(mutex_);
  std::map<int64_t, json> by_revision;
  for (const json& e : events_) {
    const auto [it, added] = by_revision.emplace(e["revision"].get<int64_t>(), e);
    if (!added) {
      EXPECT_EQ(it->second, e) << "two events of revision " << it->first;
    }
  }
  // Submitted 1, running 2, "one" 3, done 4, accepted 5 (the worker's
  // "done" may be snapshot after the accept: then it says 5 too).
  EXPECT_EQ(by_revision.count(3), 1u);
  EXPECT_EQ(by_revision.rbegin()->first, 5);
  EXPECT_EQ(by_revision.rbegin()->second, *runner_.JobJson("job-1"));
  EXPECT_EQ(by_revision.rbegin()->second["accepted_entry"], "wand-y");
}

TEST_F(RunnerTest, FailedAndThrowingJobsSayWhy) {
  json job = Run([](JobContext&) -> core::Result<JobOutput> { return core::Fail("too few"); });
  EXPECT_EQ(job["state"], "failed");
  EXPECT_EQ(job["error"], "too few");
  EXPECT_TRUE(job["result"].is_null());
  EXPECT_EQ(runner_.Output(job["job"]).error().code, core::ErrorCode::kConflict);
  job = Run([](JobContext&) -> core::Result<JobOutput> {
    STATION_CHECK(false, "bug");
    return Output(0.0);
  });
  EXPECT_EQ(job["state"], "failed");
  EXPECT_THAT(job["error"].get<std::string>(), HasSubstr("internal error"));
  EXPECT_EQ(runner_.Output("job-9").error().code, core::ErrorCode::kNotFound);
}

// Cancel while the work runs: the next Progress() stops it.
TEST_F(RunnerTest, CancelStopsAtTheNextProgressLine) {
  std::promise<void> started, cancelled;
  auto cancelled_future = cancelled.get_future().share();
  bool reached_end = false;
  auto id = runner_.Submit("pivot", {}, [&](JobContext& c) -> core::Result<JobOutput> {
    c.Progress("started");
    started.set_value();
    cancelled_future.wait();
    c.Progress("after the cancel");  // throws
    reached_end = true;
    return Output(1.0);
  });
  ASSERT_TRUE(id.ok());
  started.get_future().wait();
  // One job at a time.
  auto second =
      runner_.Submit("wand", {}, [](JobContext&) { return core::Result<JobOutput>(Output(0)); });
  ASSERT_FALSE(second.ok());
  EXPECT_EQ(second.error().code, core::ErrorCode::kConflict);
  EXPECT_THAT(second.error().message, HasSubstr(*id));
  ASSERT_TRUE(runner_.Cancel(*id).ok());
  cancelled.set_value();
  runner_.WaitIdle();
  const json job = *runner_.JobJson(*id);
  EXPECT_EQ(job["state"], "cancelled");
  EXPECT_EQ(job["progress"], json({"started"}));
  EXPECT_FALSE(reached_end);
  EXPECT_EQ(runner_.Cancel(*id).error().code, core::ErrorCode::kConflict);
  EXPECT_EQ(runner_.Cancel("job-77").error().code, core::ErrorCode::kNotFound);
}

TEST(JobRunner, ForgetsTheOldestFinishedJobs) {
  JobRunner runner(nullptr, /*max_kept=*/2);
  std::vector<std::string> ids;
  for (int i = 0; i < 4; ++i) {
    auto id =
        runner.Submit("wand", {}, [i](JobContext&) { return core::Result<JobOutput>(Output(i)); });
    ASSERT_TRUE(id.ok());
    ids.push_back(*id);
    runner.WaitIdle();
  }
  EXPECT_FALSE(runner.JobJson(ids[0]).has_value());
  EXPECT_FALSE(runner.JobJson(ids[1]).has_value());
  EXPECT_TRUE(runner.JobJson(ids[3]).has_value());
}

// Destroying the runner while a job runs cancels it and joins.
TEST(JobRunner, DestructionCancelsTheRunningJob) {
  std::promise<void> started;
  std::atomic<int> lines{0};
  std::chrono::steady_clock::time_point destroying;
  {
    JobRunner runner(nullptr);
    ASSERT_TRUE(runner
                    .Submit("wand", {},
                            [&](JobContext& c) -> core::Result<JobOutput> {
                              started.set_value();
                              while (true) {
                                c.Progress("tick");
                                ++lines;
                                std::this_thread::sleep_for(std::chrono::milliseconds(1));
                              }
                            })
                    .ok());
    started.get_future().wait();
    destroying = std::chrono::steady_clock::now();
  }
  // The work stopped at its next line (1 ms apart), not after some timeout.
  EXPECT_LT(std::chrono::steady_clock::now() - destroying, std::chrono::milliseconds(500));
}

}  // namespace
}  // namespace station::server::setup
