// The job runner: one worker thread, one job queued or running at a time.
#include "server/setup/calibration_jobs.h"

#include <spdlog/spdlog.h>

#include <exception>
#include <utility>

namespace station::server::setup {

using nlohmann::json;

JobContext::JobContext(std::function<void(const std::string&)> on_progress,
                       const std::atomic<bool>& cancel)
    : on_progress_(std::move(on_progress)), cancel_(cancel) {}

void JobContext::Progress(const std::string& line) {
  CheckCancelled();
  on_progress_(line);
  CheckCancelled();
}

void JobContext::CheckCancelled() const {
  if (cancel_.load()) throw JobCancelled{};
}

std::function<void(const std::string&)> JobContext::ProgressFunction() {
  return [this](const std::string& line) { Progress(line); };
}

std::string ToString(JobState state) {
  switch (state) {
    case JobState::kQueued:
      return "queued";
    case JobState::kRunning:
      return "running";
    case JobState::kDone:
      return "done";
    case JobState::kFailed:
      return "failed";
    case JobState::kCancelled:
      return "cancelled";
  }
  return "failed";
}

JobRunner::JobRunner(std::function<void(const json&)> on_change, size_t max_kept)
    : on_change_(std::move(on_change)), max_kept_(std::max<size_t>(max_kept, 1)) {
  worker_ = std::thread([this] { Loop(); });
}

JobRunner::~JobRunner() {
  {
    std::lock_guard lock(mutex_);
    stop_ = true;
    if (pending_) pending_->cancel = true;
  }
  wake_.notify_all();
  worker_.join();
}

core::Result<std::string> JobRunner::Submit(const std::string& kind, json details, JobWork work) {
  std::string id;
  {
    std::lock_guard lock(mutex_);
    if (pending_) {
      return core::Conflict("calibration job " + pending_->id + " (" + pending_->kind +
                            ") is still running: wait for it to finish or cancel it");
    }
    id = "job-" + std::to_string(next_id_++);
    auto job = std::make_unique<Job>();
    job->id = id;
    job->kind = kind;
    job->details = std::move(details);
    job->work = std::move(work);
    pending_ = job.get();
    jobs_.emplace(id, std::move(job));
    order_.push_back(id);
    Forget();
  }
  wake_.notify_all();
  Notify(id);
  return id;
}

// Drops the oldest finished jobs beyond max_kept_. Caller holds mutex_.
void JobRunner::Forget() {
  while (order_.size() > max_kept_) {
    auto it = jobs_.find(order_.front());
    if (it != jobs_.end() && it->second.get() == pending_) break;
    jobs_.erase(order_.front());
    order_.pop_front();
  }
}

core::Status JobRunner::Cancel(const std::string& id) {
  {
    std::lock_guard lock(mutex_);
    auto it = jobs_.find(id);
    if (it == jobs_.end()) return core::NotFound("no calibration job '" + id + "'");
    Job& job = *it->second;
    if (job.state != JobState::kQueued && job.state != JobState::kRunning) {
      return core::Conflict("calibration job " + id + " has finished (" + ToString(job.state) +
                            ")");
    }
    job.cancel = true;
  }
  wake_.notify_all();
  return core::OkStatus();
}

json JobRunner::JsonLocked(const Job& job) const {
  json j = job.details.is_object() ? job.details : json::object();
  j["job"] = job.id;
  j["kind"] = job.kind;
  // A queued job shows as running (the API's states); it starts at once.
  j["state"] = ToString(job.state == JobState::kQueued ? JobState::kRunning : job.state);
  j["revision"] = job.revision;
  j["progress"] = job.progress;
  j["error"] = job.error ? json(*job.error) : json(nullptr);
  j["result"] = job.output ? job.output->result : json(nullptr);
  j["card"] = job.output ? json::parse(calib::EncodeCard(job.output->card)) : json(nullptr);
  j["accepted_entry"] = job.accepted_entry ? json(*job.accepted_entry) : json(nullptr);
  return j;
}

std::optional<json> JobRunner::JobJson(const std::string& id) const {
  std::lock_guard lock(mutex_);
  auto it = jobs_.find(id);
  if (it == jobs_.end()) return std::nullopt;
  return JsonLocked(*it->second);
}

core::Result<JobRunner::Finished> JobRunner::Output(const std::string& id) const {
  std::lock_guard lock(mutex_);
  auto it = jobs_.find(id);
  if (it == jobs_.end()) return core::NotFound("no calibration job '" + id + "'");
  const Job& job = *it->second;
  if (job.state != JobState::kDone) {
    return core::Conflict(
        "calibration job " + id + " is not done (" +
        ToString(job.state == JobState::kQueued ? JobState::kRunning : job.state) + ")");
  }
  return Finished{job.kind, job.output, job.accepted_entry};
}

void JobRunner::MarkAccepted(const std::string& id, const std::string& entry_id) {
  {
    std::lock_guard lock(mutex_);
    auto it = jobs_.find(id);
    if (it == jobs_.end()) return;
    it->second->accepted_entry = entry_id;
    ++it->second->revision;
  }
  Notify(id);
}

void JobRunner::WaitIdle() {
  std::unique_lock lock(mutex_);
  idle_.wait(lock, [this] { return pending_ == nullptr; });
}

void JobRunner::Notify(const std::string& id) {
  if (!on_change_) return;
  auto j = JobJson(id);
  if (j) on_change_(*j);
}

void JobRunner::Loop() {
  std::unique_lock lock(mutex_);
  while (true) {
    wake_.wait(lock,
               [this] { return stop_ || (pending_ && pending_->state == JobState::kQueued); });
    if (!pending_ || pending_->state != JobState::kQueued) {
      if (stop_) return;
      continue;
    }
    Job& job = *pending_;
    job.state = JobState::kRunning;
    ++job.revision;
    lock.unlock();
    Run(job);
    lock.lock();
    if (stop_) return;
  }
}

// Runs one job's work without the lock and records how it ended.
void JobRunner::Run(Job& job) {
  const std::string id = job.id;
  Notify(id);
  JobContext context(
      [this, &job](const std::string& line) {
        {
          std::lock_guard lock(mutex_);
          job.progress.push_back(line);
          ++job.revision;
        }
        Notify(job.id);
      },
      job.cancel);
  JobState state = JobState::kFailed;
  std::optional<std::string> error;
  std::shared_ptr<const JobOutput> output;
  try {
    context.CheckCancelled();
    auto result = job.work(context);
    context.CheckCancelled();  // a cancel during the last stage still counts
    if (result.ok()) {
      output = std::make_shared<const JobOutput>(std::move(*result));
      state = JobState::kDone;
    } else {
      error = result.error().message;
    }
  } catch (const JobContext::JobCancelled&) {
    state = JobState::kCancelled;
    error = "cancelled";
  } catch (const std::exception& e) {
    // A broken precondition is a bug; the job still ends with one line.
    spdlog::error("calibration {} ({}): internal error: {}", id, job.kind, e.what());
    error = std::string("internal error: ") + e.what();
  }
  {
    std::lock_guard lock(mutex_);
    job.state = state;
    ++job.revision;
    job.error = error;
    job.output = output;
    job.work = nullptr;  // frees what the work captured (frames, images)
    // Free for the next job before anyone hears this one ended.
    pending_ = nullptr;
    Forget();
  }
  idle_.notify_all();
  Notify(id);
}

}  // namespace station::server::setup
