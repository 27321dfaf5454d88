// The set-up calibration steps as jobs: a solve request
// ({"kind","capture",...options}, SETUP_API.md) is checked against the
// station's captures and what is in force, then turned into the work the
// job runner runs: the calib library calls of the `calib` CLI on the
// capture's recording or stills, giving the same output file and card.
#pragma once

#include <filesystem>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>

#include "core/files.h"
#include "core/result.h"
#include "core/rigid_fit.h"
#include "server/setup/calibration_jobs.h"
#include "server/setup/camera_resolve_job.h"

namespace station::server::setup {

// What a solve reads besides its request, taken when it is submitted (a
// job keeps working on these even if another result is accepted meanwhile).
struct SolveContext {
  std::filesystem::path captures_dir;  // DATA/captures: <id>.jsonl, <id>/<camera>-NNNN.png
  core::Calibration calibration;       // in force (frame, pivot, verify; orders wand cameras)
  std::string calibration_source;      // the card's input path for it; "" when not a file
  core::ToolDefinition tool;           // in force (pivot)
  std::string tool_source;
  // Kept intrinsics by camera (wand), and the file each came from (card).
  std::map<std::string, core::CameraIntrinsicsFile> intrinsics;
  std::map<std::string, std::string> intrinsics_paths;
  std::optional<core::PointSet> default_frame;  // frame: "default"
  // True while capture `id` is still recording (409); unset: never.
  std::function<bool(const std::string& id)> capture_recording;
  // The running pipeline (kind "camera": a live re-solve); unset: none.
  std::optional<LiveTracking> live;
};

struct PlannedJob {
  std::string kind;
  nlohmann::json details;  // merged into the job's JSON: {"capture": ID, ...}
  JobWork work;
};

// The shortest wand for the workspace, as a fraction of its edge: the wand
// length sets the calibration's scale, and a wand length error dL shows as
// dL * W / L across a workspace of edge W, so a wand under a tenth of the
// edge would magnify it more than tenfold (commercial wands are 250-500 mm
// for room-sized volumes).
constexpr double kMinWandFractionOfWorkspace = 0.1;

// Checks `request` (a JSON object). Errors: kInvalidArgument for a bad kind
// or option, naming the field (HTTP 422); kNotFound for an unknown capture
// (or camera, kind "camera"); kConflict for a capture still recording. Nothing is read beyond the
// capture's listing (the recording is loaded by the job).
core::Result<PlannedJob> PlanSolve(const nlohmann::json& request, const SolveContext& context);

// The two steps whose library functions are not in this build yet
// (calib/frame_labelling.h's CalibrateWorldFromRecording, calib/verification.h):
// each is one function that the job calls.
struct FrameSolveRequest {
  std::filesystem::path recording;
  core::PointSet frame;
  nlohmann::json ground_plane;  // false, or a ground_plane.json object
  core::Calibration calibration;
};
core::Result<JobOutput> SolveWorldFrame(JobContext& context, const FrameSolveRequest& request);

struct VerifySolveRequest {
  std::map<std::string, std::filesystem::path> recordings;  // "jitter", "wand", "touch"
  double wand_length_mm = 0.0;
  core::Calibration calibration;
  core::ToolDefinition tool;
  // The files of the calibration and tool verified ("" when not a file):
  // the report's card names them, so it stays with what it checked.
  std::string calibration_source, tool_source;
};
core::Result<JobOutput> SolveVerification(JobContext& context, const VerifySolveRequest& request);

}  // namespace station::server::setup
