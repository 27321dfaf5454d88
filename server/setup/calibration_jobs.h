// The calibration job runner: one set-up calibration step (wand, frame,
// pivot, intrinsics, verification) at a time on a worker thread, as library
// calls, with progress lines, a cancel and the finished job's output kept
// for accept. A second job while one is queued or running is refused
// (Conflict, HTTP 409): solves take seconds, and two at once would only
// compete for the same cores.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "calib/card.h"
#include "core/files.h"
#include "core/result.h"
#include "core/rigid_fit.h"

namespace station::server::setup {

// What a finished job produced: the result shown to the user, its card, the
// output file's name and bytes (as the CLI writes them) and the value that
// accept puts in force (exactly one of the optionals, none for a report).
struct JobOutput {
  nlohmann::json result;
  calib::CalibrationCard card;  // created_utc and output are set when it is saved
  std::string output_name;      // "calibration.json", "tool.json", "left.cam.json", ...
  std::string output_contents;
  std::optional<core::Calibration> calibration;
  std::optional<core::ToolDefinition> tool;
  std::optional<core::CameraIntrinsicsFile> intrinsics;
  // The calibration in force the result was made from (a world frame or a
  // camera re-solve changes it): accepting it once another is in force
  // would undo that one, so accept refuses.
  std::optional<core::Calibration> derived_from;
};

// What a job's work sees: progress lines and the cancel. Progress() and
// CheckCancelled() throw JobCancelled once a cancel was asked for, so a
// library call stops at its next progress line (calib code is exception
// safe; a stage between two lines, e.g. one bundle adjustment, runs to its
// end).
class JobContext {
 public:
  struct JobCancelled {};  // deliberately no std::exception: nothing converts it

  JobContext(std::function<void(const std::string&)> on_progress, const std::atomic<bool>& cancel);
  void Progress(const std::string& line);
  void CheckCancelled() const;
  // Progress() as a calib options' `progress` callback.
  std::function<void(const std::string&)> ProgressFunction();

 private:
  std::function<void(const std::string&)> on_progress_;
  const std::atomic<bool>& cancel_;
};

using JobWork = std::function<core::Result<JobOutput>(JobContext&)>;

enum class JobState { kQueued, kRunning, kDone, kFailed, kCancelled };
std::string ToString(JobState state);  // "queued", "running", "done", "failed", "cancelled"

class JobRunner {
 public:
  // `on_change(job_json)`: after every progress line and state change, on
  // the worker thread (a cancelled job's end too), or on the caller of
  // MarkAccepted, no lock held, so two threads' calls may arrive out of
  // order: the JSON's "revision" (counting the job's changes) says which
  // is the newer.
  // `max_kept`: finished jobs remembered (the oldest are forgotten).
  explicit JobRunner(std::function<void(const nlohmann::json& job)> on_change,
                     size_t max_kept = 32);
  ~JobRunner();  // cancels the running job and joins the worker
  JobRunner(const JobRunner&) = delete;
  JobRunner& operator=(const JobRunner&) = delete;

  // Queues `work`; returns the job id ("job-N"). Conflict while another
  // job is queued or running. `details` are merged into the job's JSON
  // (e.g. the capture).
  core::Result<std::string> Submit(const std::string& kind, nlohmann::json details, JobWork work);
  // Asks the job to stop. NotFound for an unknown job, Conflict when it
  // has finished.
  core::Status Cancel(const std::string& id);
  // {"job","kind","state","revision","progress","error","result","card",
  // "accepted_entry", ...details}; nullopt for an unknown job.
  std::optional<nlohmann::json> JobJson(const std::string& id) const;
  // A done job's kind and output. NotFound, or Conflict when not done.
  struct Finished {
    std::string kind;
    std::shared_ptr<const JobOutput> output;
    std::optional<std::string> accepted_entry;
  };
  core::Result<Finished> Output(const std::string& id) const;
  void MarkAccepted(const std::string& id, const std::string& entry_id);
  // Blocks until no job is queued or running (tests, shutdown).
  void WaitIdle();

 private:
  struct Job {
    std::string id;
    std::string kind;
    nlohmann::json details;
    JobState state = JobState::kQueued;
    std::vector<std::string> progress;
    std::optional<std::string> error;
    std::shared_ptr<const JobOutput> output;
    std::optional<std::string> accepted_entry;
    int64_t revision = 1;  // +1 for each change; events carry it
    std::atomic<bool> cancel{false};
    JobWork work;
  };
  void Loop();
  void Run(Job& job);
  nlohmann::json JsonLocked(const Job& job) const;
  void Notify(const std::string& id);
  void Forget();

  std::function<void(const nlohmann::json&)> on_change_;
  size_t max_kept_;
  mutable std::mutex mutex_;
  std::condition_variable wake_;
  std::condition_variable idle_;
  std::map<std::string, std::unique_ptr<Job>> jobs_;
  std::deque<std::string> order_;  // job ids, oldest first
  Job* pending_ = nullptr;         // queued or running
  int64_t next_id_ = 1;
  bool stop_ = false;
  std::thread worker_;
};

}  // namespace station::server::setup
