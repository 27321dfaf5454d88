// The set-up calibration service: solve jobs on captures, accept (put the
// result in force without a restart, through the hooks the server gives,
// and keep it in the history), rollback, and the camera intrinsics kept for
// the next wand solve. What REST (calibration_routes.h) calls.
#pragma once

#include <filesystem>
#include <functional>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>

#include "core/files.h"
#include "core/result.h"
#include "core/rigid_fit.h"
#include "server/setup/calibration_jobs.h"
#include "server/setup/calibration_store.h"
#include "server/setup/camera_resolve_job.h"

namespace station::server::setup {

// The server's side of the service: where the data lives and what is in
// force. The hooks are called from request threads and the job worker;
// they must be thread-safe.
struct CalibrationServiceOptions {
  // DATA: captures/<id>.jsonl are read; calibration/ (history) and
  // intrinsics/ are written.
  std::filesystem::path data_dir;
  std::function<core::Calibration()> calibration_in_force;
  std::function<core::ToolDefinition()> tool_in_force;
  // Put an accepted (or rolled-back-to) result in force, hot: the tracking
  // pipeline's calibration and its card (sessions record it), or the tool.
  // An error leaves what was in force unchanged.
  std::function<core::Status(const core::Calibration&, const nlohmann::json& card)>
      apply_calibration;
  std::function<core::Status(const core::ToolDefinition&)> apply_tool;
  // A JSON text for every /ws/live client: {"type":"calibration",...}.
  std::function<void(std::string)> broadcast;
  // Optional: true while capture `id` records (a solve on it is refused).
  std::function<bool(const std::string& id)> capture_recording;
  // Optional: the calibration frame a frame solve with "frame":"default" uses.
  std::optional<core::PointSet> default_frame;
  // Optional: the running pipeline, for kind "camera" (a live re-solve).
  std::optional<LiveTracking> live;
  size_t max_jobs_kept = 32;

  // Every hook but the optional ones is set.
  core::Status Validate() const;
};

class CalibrationService {
 public:
  // Opens the history under options.data_dir/calibration. Error when the
  // options are invalid or the folder cannot be made.
  static core::Result<std::unique_ptr<CalibrationService>> Create(
      CalibrationServiceOptions options);
  ~CalibrationService();  // cancels a running job

  // POST /api/calibration/solve: the job id. Errors as PlanSolve, and
  // Conflict while another job runs.
  core::Result<std::string> Solve(const nlohmann::json& request);
  std::optional<nlohmann::json> Job(const std::string& id) const;
  core::Status Cancel(const std::string& id);
  // Saves a done job's result as a history entry and puts it in force
  // (hooks for calibrations and tools; kept intrinsics for intrinsics; a
  // verification report is only kept). A second accept of one job answers
  // the entry it made. NotFound, Conflict when not done; a failing hook
  // leaves nothing new on disk and what was in force unchanged.
  core::Result<CalibrationEntry> Accept(const std::string& job_id);
  // {"current":ID|null,"current_tool":ID|null,"entries":[ENTRY...]} newest first.
  nlohmann::json History() const;
  // Puts an earlier entry in force again. NotFound; kInvalidArgument for a
  // verification report (nothing to put in force).
  core::Result<CalibrationEntry> Rollback(const std::string& entry_id);

  // PUT /api/cameras/{name}/intrinsics: `text` is a .cam.json naming `camera`.
  core::Result<core::CameraIntrinsicsFile> PutIntrinsics(const std::string& camera,
                                                         const std::string& text);
  // {"cameras":{"left":{.cam.json}, ...}}
  nlohmann::json KeptIntrinsicsJson() const;

  const CalibrationStore& store() const { return *store_; }
  // Blocks until no job runs (tests).
  void WaitIdle() { runner_->WaitIdle(); }

 private:
  explicit CalibrationService(CalibrationServiceOptions options);
  core::Status PutInForce(const CalibrationEntry& entry, const JobOutput& value);
  core::Result<CalibrationEntry> SaveEntry(const std::string& kind, const std::string& job_id,
                                           const JobOutput& output);
  void Broadcast(const std::string& event, const nlohmann::json& body) const;
  std::string InForceSince() const;

  CalibrationServiceOptions options_;
  std::unique_ptr<CalibrationStore> store_;
  KeptIntrinsics kept_;
  std::mutex accept_mutex_;  // one accept or rollback at a time
  std::unique_ptr<JobRunner> runner_;
};

}  // namespace station::server::setup
