// Solve requests -> jobs: option checks per kind, then the calib library
// calls on the capture, with the CLI's cards (calib/result_cards.h).
#include "server/setup/calibration_solvers.h"

#include <algorithm>
#include <cmath>
#include <initializer_list>
#include <map>
#include <optional>
#include <set>
#include <utility>
#include <vector>

#include "calib/card.h"
#include "calib/frame_labelling.h"
#include "calib/intrinsics_calibration.h"
#include "calib/pivot_calibration.h"
#include "calib/result_cards.h"
#include "calib/verification.h"
#include "calib/wand_calibration.h"
#include "core/io/file_io.h"
#include "core/json_doc.h"
#include "server/setup/calibration_store.h"

namespace station::server::setup {
namespace {

namespace fs = std::filesystem;
using core::Fail;
using core::Result;
using nlohmann::json;

// ---- request options ----

// Every key of the request is one this kind knows (a typo is named, not ignored).
core::Status CheckKeys(const json& request, const std::string& kind,
                       std::initializer_list<const char*> allowed) {
  for (const auto& [key, value] : request.items()) {
    if (key == "kind") continue;
    if (std::find_if(allowed.begin(), allowed.end(), [&](const char* a) { return key == a; }) ==
        allowed.end()) {
      return Fail("unknown option \"" + key + "\" for a " + kind + " solve");
    }
  }
  return core::OkStatus();
}

// A number in (min, max]; `fallback` when absent (nullopt: required).
Result<double> Number(const json& request, const char* name, std::optional<double> fallback,
                      double min, double max) {
  auto it = request.find(name);
  if (it == request.end()) {
    if (fallback) return *fallback;
    return Fail(std::string("missing option \"") + name + "\"");
  }
  if (!it->is_number()) return Fail(std::string("option \"") + name + "\" must be a number");
  const double v = it->get<double>();
  if (!std::isfinite(v) || !(v > min) || v > max) {
    return Fail(std::string("option \"") + name + "\" must be in (" + std::to_string(min) + ", " +
                std::to_string(max) + "], got " + it->dump());
  }
  return v;
}

Result<int> Integer(const json& request, const char* name, std::optional<int> fallback, int min,
                    int max) {
  auto it = request.find(name);
  if (it == request.end()) {
    if (fallback) return *fallback;
    return Fail(std::string("missing option \"") + name + "\"");
  }
  if (!it->is_number_integer() || it->get<int64_t>() < min || it->get<int64_t>() > max) {
    return Fail(std::string("option \"") + name + "\" must be an integer from " +
                std::to_string(min) + " to " + std::to_string(max) + ", got " + it->dump());
  }
  return static_cast<int>(it->get<int64_t>());
}

Result<bool> Bool(const json& request, const char* name, bool fallback) {
  auto it = request.find(name);
  if (it == request.end()) return fallback;
  if (!it->is_boolean()) return Fail(std::string("option \"") + name + "\" must be true or false");
  return it->get<bool>();
}

// A capture id naming a finished capture whose recording exists.
Result<std::string> CaptureId(const SolveContext& context, const json& value,
                              const std::string& field) {
  if (!value.is_string() || !IsSafeId(value.get<std::string>())) {
    return Fail("option \"" + field + "\" must be a capture id (1 to 64 of A-Z a-z 0-9 _ -)");
  }
  const std::string id = value.get<std::string>();
  if (context.capture_recording && context.capture_recording(id)) {
    return core::Conflict("capture " + id + " is still recording: stop it first");
  }
  std::error_code ec;
  if (!fs::exists(context.captures_dir / (id + ".jsonl"), ec) &&
      !fs::is_directory(context.captures_dir / id, ec)) {
    return core::NotFound("no capture '" + id + "'");
  }
  return id;
}

Result<fs::path> Recording(const SolveContext& context, const json& request,
                           const char* field = "capture") {
  auto it = request.find(field);
  if (it == request.end()) return Fail(std::string("missing option \"") + field + "\"");
  auto id = CaptureId(context, *it, field);
  if (!id.ok()) return id.error();
  const fs::path path = context.captures_dir / (*id + ".jsonl");
  std::error_code ec;
  if (!fs::exists(path, ec)) return core::NotFound("capture " + *id + " has no recording");
  return path;
}

// A card input for something in force: its file when known.
calib::CardInput InForceInput(const std::string& role, const std::string& source) {
  if (source.empty()) return {role, "in force", ""};
  return calib::CardInputFile(role, source);
}

json ParseJson(const std::string& text) { return json::parse(text); }

Result<std::vector<core::FrameMessage>> LoadRecording(JobContext& context, const fs::path& path) {
  auto frames = core::LoadFrameRecording(path);
  if (!frames.ok()) return frames.error();
  context.Progress(path.filename().string() + ": " + std::to_string(frames->size()) +
                   " frame messages");
  return frames;
}

// ---- wand ----

struct WandJob {
  fs::path recording;
  calib::WandOptions options;
  SolveContext context;
};

// The cameras that saw both wand ends at least once, the calibration in
// force's order first (its first is the reference), then by name.
Result<std::vector<std::string>> WandCameras(const std::vector<core::FrameMessage>& frames,
                                             const WandJob& job) {
  std::set<std::string> all, seen;
  for (const auto& f : frames) {
    all.insert(f.camera);
    bool a = false, b = false;
    for (const auto& m : f.markers) {
      a = a || m.id == job.options.id_a;
      b = b || m.id == job.options.id_b;
    }
    if (a && b) seen.insert(f.camera);
  }
  const std::string ids =
      std::to_string(job.options.id_a) + " and " + std::to_string(job.options.id_b);
  if (all.size() < 2) {
    return Fail(
        "the recording holds frames of " +
        (all.empty() ? std::string("no camera") : "one camera only ('" + *all.begin() + "')") +
        ": wand calibration needs at least 2 cameras");
  }
  if (seen.size() < 2) {
    return Fail((seen.empty() ? std::string("no camera") : "only camera '" + *seen.begin() + "'") +
                " saw both wand markers (" + ids +
                "): wand calibration needs at least 2 cameras seeing the wand");
  }
  std::vector<std::string> names;
  for (const auto& cam : job.context.calibration.cameras) {
    if (seen.count(cam.name())) names.push_back(cam.name());
  }
  for (const auto& name : seen) {
    if (std::find(names.begin(), names.end(), name) == names.end()) names.push_back(name);
  }
  return names;
}

// The kept intrinsics of `names`, or which cameras lack them.
Result<std::vector<core::CameraIntrinsicsFile>> WandIntrinsics(
    const std::vector<std::string>& names, const SolveContext& context) {
  std::vector<core::CameraIntrinsicsFile> out;
  std::string missing;
  for (const auto& name : names) {
    auto it = context.intrinsics.find(name);
    if (it == context.intrinsics.end()) {
      missing += (missing.empty() ? "'" : ", '") + name + "'";
    } else {
      out.push_back(it->second);
    }
  }
  if (!missing.empty()) {
    return Fail("no intrinsics for camera " + missing +
                ": PUT /api/cameras/NAME/intrinsics with its .cam.json, or solve and accept an "
                "intrinsics job from a board capture");
  }
  return out;
}

json WandResultJson(const calib::WandCalibrationResult& r, const std::string& reference) {
  json cameras = json::array();
  for (size_t c = 0; c < r.cameras.size(); ++c) {
    cameras.push_back({{"name", r.cameras[c].name},
                       {"rms_px", r.cameras[c].rms_px},
                       {"observations", r.cameras[c].observations},
                       {"centre_mm", core::ToJson(r.calibration.cameras[c].CentreInWorld())}});
  }
  return {{"cameras", cameras},
          {"reference", reference},
          {"samples", r.samples},
          {"rejected_observations", r.rejected_observations},
          {"length_mean_error_mm", r.length_mean_error_mm},
          {"length_sd_mm", r.length_sd_mm},
          {"extent_mm", core::ToJson(r.extent_mm)},
          {"coverage", r.coverage},
          {"bundle",
           {{"converged", r.bundle.converged},
            {"iterations", r.bundle.iterations},
            {"initial_rms_px", r.bundle.initial_rms_px},
            {"final_rms_px", r.bundle.final_rms_px}}},
          {"calibration", ParseJson(core::EncodeCalibration(r.calibration))}};
}

Result<JobOutput> RunWand(JobContext& context, const WandJob& job) {
  auto frames = LoadRecording(context, job.recording);
  if (!frames.ok()) return frames.error();
  auto names = WandCameras(*frames, job);
  if (!names.ok()) return names.error();
  auto intrinsics = WandIntrinsics(*names, job.context);
  if (!intrinsics.ok()) return intrinsics.error();
  calib::WandOptions options = job.options;
  options.progress = context.ProgressFunction();
  auto samples = calib::PairWandSamples(*frames, *names, options);
  if (!samples.ok()) return samples.error();
  context.Progress(std::to_string(samples->size()) +
                   " capture instants with the wand in >= 2 cameras");
  auto result = calib::CalibrateWand(*samples, *intrinsics, options);
  if (!result.ok()) return result.error();
  std::vector<calib::CardInput> inputs{calib::CardInputFile("recording", job.recording)};
  for (const auto& name : *names) {
    inputs.push_back(InForceInput("intrinsics", job.context.intrinsics_paths.count(name)
                                                    ? job.context.intrinsics_paths.at(name)
                                                    : ""));
  }
  JobOutput out;
  out.card = calib::WandCard(std::move(inputs), options, names->front(), *result);
  out.result = WandResultJson(*result, names->front());
  out.output_name = "calibration.json";
  out.output_contents = core::EncodeCalibration(result->calibration);
  out.calibration = result->calibration;
  return out;
}

Result<PlannedJob> PlanWand(const json& request, const SolveContext& context) {
  STATION_RETURN_IF_ERROR(
      CheckKeys(request, "wand", {"capture", "wand_length_mm", "ids", "refine_intrinsics"}));
  WandJob job;
  job.context = context;
  auto length = Number(request, "wand_length_mm", std::nullopt, 0.0, 10000.0);
  if (!length.ok()) return length.error();
  job.options.wand_length_mm = *length;
  if (auto it = request.find("ids"); it != request.end()) {
    if (!it->is_array() || it->size() != 2 || !(*it)[0].is_number_integer() ||
        !(*it)[1].is_number_integer() || (*it)[0] == (*it)[1] || (*it)[0] < 1 || (*it)[1] < 1 ||
        (*it)[0] > 255 || (*it)[1] > 255) {
      return Fail("option \"ids\" must be the wand's two different marker ids, e.g. [1,2]");
    }
    job.options.id_a = (*it)[0].get<int>();
    job.options.id_b = (*it)[1].get<int>();
  }
  auto refine = Bool(request, "refine_intrinsics", false);
  if (!refine.ok()) return refine.error();
  job.options.refine_intrinsics = *refine;
  const double shortest = kMinWandFractionOfWorkspace * job.options.workspace_mm;
  if (job.options.wand_length_mm < shortest) {
    return Fail("option \"wand_length_mm\": a " + core::Json(job.options.wand_length_mm).dump() +
                " mm wand is too short for the " + core::Json(job.options.workspace_mm).dump() +
                " mm workspace (at least " + core::Json(shortest).dump() +
                " mm: its length sets the scale, and its error grows by workspace / length)");
  }
  STATION_RETURN_IF_ERROR(job.options.Validate());
  auto recording = Recording(context, request);
  if (!recording.ok()) return recording.error();
  job.recording = *recording;
  return PlannedJob{"wand", {{"capture", job.recording.stem().string()}}, [job](JobContext& c) {
                      return RunWand(c, job);
                    }};
}

// ---- pivot ----

struct PivotJob {
  fs::path recording;
  calib::PivotOptions options;
  SolveContext context;
};

json PivotResultJson(const calib::PivotResult& r, const core::ToolDefinition& before) {
  return {{"tool", before.name},
          {"tip_mm", core::ToJson(r.tip_in_tool)},
          {"previous_tip_mm", core::ToJson(before.tip_in_tool)},
          {"pivot_mm", core::ToJson(r.pivot_in_world)},
          {"rmse_mm", r.rmse_mm},
          {"max_residual_mm", r.max_residual_mm},
          {"poses_used", r.poses_used},
          {"poses_rejected", r.poses_rejected},
          {"rotation_spread_deg", r.rotation_spread_deg}};
}

Result<JobOutput> RunPivot(JobContext& context, const PivotJob& job) {
  auto frames = LoadRecording(context, job.recording);
  if (!frames.ok()) return frames.error();
  calib::PivotOptions options = job.options;
  options.progress = context.ProgressFunction();
  const core::ToolDefinition& tool = job.context.tool;
  auto poses = calib::ToolPosesFromRecording(*frames, job.context.calibration, tool, options);
  if (!poses.ok()) return poses.error();
  context.CheckCancelled();
  auto result = calib::SolvePivot(std::move(*poses), options);
  if (!result.ok()) return result.error();
  JobOutput out;
  out.card = calib::PivotCard({calib::CardInputFile("recording", job.recording),
                               InForceInput("calibration", job.context.calibration_source),
                               InForceInput("tool", job.context.tool_source)},
                              tool, options, *result);
  out.result = PivotResultJson(*result, tool);
  core::ToolDefinition calibrated = tool;
  calibrated.tip_in_tool = result->tip_in_tool;
  out.output_name = "tool.json";
  out.output_contents = core::EncodeTool(calibrated);
  out.tool = calibrated;
  return out;
}

Result<PlannedJob> PlanPivot(const json& request, const SolveContext& context) {
  STATION_RETURN_IF_ERROR(CheckKeys(request, "pivot", {"capture", "min_poses", "max_rmse_mm"}));
  PivotJob job;
  job.context = context;
  auto min_poses = Integer(request, "min_poses", job.options.min_poses, 10, 100000);
  if (!min_poses.ok()) return min_poses.error();
  job.options.min_poses = *min_poses;
  auto max_rmse = Number(request, "max_rmse_mm", job.options.max_rmse_mm, 0.0, 100.0);
  if (!max_rmse.ok()) return max_rmse.error();
  job.options.max_rmse_mm = *max_rmse;
  STATION_RETURN_IF_ERROR(job.options.Validate());
  if (context.calibration.cameras.size() < 2) {
    return Fail(
        "a pivot solve needs a calibration of at least 2 cameras in force: accept a wand "
        "solve first");
  }
  auto recording = Recording(context, request);
  if (!recording.ok()) return recording.error();
  job.recording = *recording;
  return PlannedJob{"pivot", {{"capture", job.recording.stem().string()}}, [job](JobContext& c) {
                      return RunPivot(c, job);
                    }};
}

// ---- intrinsics ----

struct IntrinsicsJob {
  std::vector<std::string> images;
  std::string camera;
  calib::ChessboardOptions options;
  double max_rms_px = 1.0;
};

// A board capture's stills of `camera`: DATA/captures/<id>/<camera>-*.png|jpg, sorted.
std::vector<std::string> StillsOf(const fs::path& folder, const std::string& camera) {
  std::vector<std::string> out;
  std::error_code ec;
  for (const auto& item : fs::directory_iterator(folder, ec)) {
    const std::string name = item.path().filename().string();
    const std::string ext = item.path().extension().string();
    if (item.is_regular_file(ec) && name.rfind(camera + "-", 0) == 0 &&
        (ext == ".png" || ext == ".jpg" || ext == ".jpeg")) {
      out.push_back(item.path().string());
    }
  }
  std::sort(out.begin(), out.end());
  return out;
}

json IntrinsicsResultJson(const calib::IntrinsicsCalibrationResult& r) {
  json images = json::array();
  for (const auto& im : r.images) {
    images.push_back({{"still", fs::path(im.source).filename().string()},
                      {"used", im.used},
                      {"reason", im.reason},
                      {"rms_px", im.rms_px},
                      {"edge_width_px", im.edge_width_px}});
  }
  json out = ParseJson(core::EncodeCameraIntrinsics(r.camera));
  out["images"] = images;
  return out;
}

Result<JobOutput> RunIntrinsics(JobContext& context, const IntrinsicsJob& job) {
  calib::ChessboardOptions options = job.options;
  options.progress = context.ProgressFunction();
  context.Progress("calibrating camera " + job.camera + " from " +
                   std::to_string(job.images.size()) + " stills");
  auto result = calib::CalibrateIntrinsicsFromImages(job.images, job.camera, options);
  if (!result.ok()) return result.error();
  std::vector<calib::CardInput> inputs;
  for (const auto& p : job.images) inputs.push_back(calib::CardInputFile("image", p));
  JobOutput out;
  out.card = calib::IntrinsicsCard(std::move(inputs), job.camera, options, job.images.size(),
                                   job.max_rms_px, *result);
  out.result = IntrinsicsResultJson(*result);
  out.output_name = job.camera + ".cam.json";
  out.output_contents = core::EncodeCameraIntrinsics(result->camera);
  out.intrinsics = result->camera;
  return out;
}

// "board": {"cols":9,"rows":6,"square_mm":25}.
core::Status ParseBoard(const json& request, calib::ChessboardOptions* options) {
  auto it = request.find("board");
  if (it == request.end())
    return Fail("missing option \"board\" ({\"cols\",\"rows\",\"square_mm\"})");
  if (!it->is_object()) return Fail("option \"board\" must be {\"cols\",\"rows\",\"square_mm\"}");
  for (const auto& [key, value] : it->items()) {
    if (key != "cols" && key != "rows" && key != "square_mm")
      return Fail("unknown field \"board." + key + "\"");
  }
  auto cols = Integer(*it, "cols", std::nullopt, 2, 100);
  if (!cols.ok()) return Fail("board: " + cols.error().message);
  auto rows = Integer(*it, "rows", std::nullopt, 2, 100);
  if (!rows.ok()) return Fail("board: " + rows.error().message);
  auto square = Number(*it, "square_mm", std::nullopt, 0.0, 1000.0);
  if (!square.ok()) return Fail("board: " + square.error().message);
  options->cols = *cols;
  options->rows = *rows;
  options->square_mm = *square;
  auto valid = options->Validate();
  if (!valid.ok()) return Fail("option \"board\": " + valid.error().message);
  return core::OkStatus();
}

Result<PlannedJob> PlanIntrinsics(const json& request, const SolveContext& context) {
  STATION_RETURN_IF_ERROR(CheckKeys(
      request, "intrinsics", {"capture", "camera", "board", "max_rms_px", "fix_aspect_ratio"}));
  IntrinsicsJob job;
  auto camera = request.find("camera");
  if (camera == request.end() || !camera->is_string() || !IsSafeId(camera->get<std::string>()))
    return Fail("option \"camera\" must be a camera name (1 to 64 of A-Z a-z 0-9 _ -)");
  job.camera = camera->get<std::string>();
  STATION_RETURN_IF_ERROR(ParseBoard(request, &job.options));
  auto max_rms = Number(request, "max_rms_px", job.max_rms_px, 0.0, 100.0);
  if (!max_rms.ok()) return max_rms.error();
  job.max_rms_px = *max_rms;
  auto fix = Bool(request, "fix_aspect_ratio", false);
  if (!fix.ok()) return fix.error();
  job.options.fix_aspect_ratio = *fix;
  auto it = request.find("capture");
  if (it == request.end()) return Fail("missing option \"capture\"");
  auto id = CaptureId(context, *it, "capture");
  if (!id.ok()) return id.error();
  job.images = StillsOf(context.captures_dir / *id, job.camera);
  if (static_cast<int>(job.images.size()) < job.options.min_images) {
    return Fail("capture " + *id + " has " + std::to_string(job.images.size()) +
                " stills of camera '" + job.camera + "', " +
                std::to_string(job.options.min_images) + " needed");
  }
  return PlannedJob{"intrinsics", {{"capture", *id}, {"camera", job.camera}}, [job](JobContext& c) {
                      return RunIntrinsics(c, job);
                    }};
}

// ---- frame and verify ----

Result<PlannedJob> PlanFrame(const json& request, const SolveContext& context) {
  STATION_RETURN_IF_ERROR(CheckKeys(request, "frame", {"capture", "frame", "ground_plane"}));
  FrameSolveRequest job;
  job.calibration = context.calibration;
  const json frame = request.value("frame", json("default"));
  if (frame == json("default")) {
    if (!context.default_frame) {
      return Fail(
          "option \"frame\": no default frame is configured on this station; give the "
          "frame.json object");
    }
    job.frame = *context.default_frame;
  } else if (frame.is_object()) {
    auto parsed = core::ParsePointSet(frame.dump(), "frame");
    if (!parsed.ok()) return Fail("option \"frame\": " + parsed.error().message);
    job.frame = *parsed;
  } else {
    return Fail("option \"frame\" must be \"default\" or a frame.json object");
  }
  job.ground_plane = request.value("ground_plane", json(false));
  if (job.ground_plane != json(false) && !job.ground_plane.is_object()) {
    return Fail("option \"ground_plane\" must be false or a ground_plane.json object");
  }
  if (context.calibration.cameras.size() < 2) {
    return Fail("a frame solve needs the wand-solved calibration of at least 2 cameras in force");
  }
  auto recording = Recording(context, request);
  if (!recording.ok()) return recording.error();
  job.recording = *recording;
  return PlannedJob{"frame", {{"capture", job.recording.stem().string()}}, [job](JobContext& c) {
                      return SolveWorldFrame(c, job);
                    }};
}

Result<PlannedJob> PlanVerify(const json& request, const SolveContext& context) {
  STATION_RETURN_IF_ERROR(CheckKeys(request, "verify", {"captures", "wand_length_mm"}));
  VerifySolveRequest job;
  job.calibration = context.calibration;
  job.tool = context.tool;
  job.calibration_source = context.calibration_source;
  job.tool_source = context.tool_source;
  auto captures = request.find("captures");
  if (captures == request.end() || !captures->is_object() || captures->empty()) {
    return Fail(
        "option \"captures\" must be {\"jitter\":ID,\"wand\":ID,\"touch\":ID} (any of them)");
  }
  for (const auto& [test, id] : captures->items()) {
    if (test != "jitter" && test != "wand" && test != "touch")
      return Fail("unknown verification test \"captures." + test + "\"");
    auto recording = Recording(context, *captures, test.c_str());
    if (!recording.ok()) return recording.error();
    job.recordings[test] = *recording;
  }
  const std::optional<double> no_wand =
      captures->contains("wand") ? std::nullopt : std::optional<double>(0.0);
  auto length = Number(request, "wand_length_mm", no_wand, 0.0, 10000.0);
  if (!length.ok()) return length.error();
  job.wand_length_mm = *length;
  json details = json::object();
  for (const auto& [test, path] : job.recordings) details["captures"][test] = path.stem().string();
  return PlannedJob{"verify", details, [job](JobContext& c) { return SolveVerification(c, job); }};
}

// Kind "camera": the live re-solve of one camera's pose (camera_resolve_job.h).
Result<PlannedJob> PlanCamera(const json& request, const SolveContext& context) {
  if (!context.live) return core::Unavailable("this server has no live tracking to re-solve from");
  auto parsed = ParseCameraResolve(request, context.calibration, context.tool);
  if (!parsed.ok()) return parsed.error();
  parsed->calibration_source = context.calibration_source;
  json details = {{"camera", parsed->camera}, {"seconds", parsed->seconds}};
  return PlannedJob{"camera", details, [job = *parsed, live = *context.live](JobContext& c) {
                      return RunCameraResolve(c, job, live);
                    }};
}

}  // namespace

Result<PlannedJob> PlanSolve(const json& request, const SolveContext& context) {
  auto kind = request.find("kind");
  if (kind == request.end() || !kind->is_string()) {
    return Fail("option \"kind\" must be one of wand, frame, pivot, verify, intrinsics, camera");
  }
  const std::string k = kind->get<std::string>();
  if (k == "wand") return PlanWand(request, context);
  if (k == "pivot") return PlanPivot(request, context);
  if (k == "intrinsics") return PlanIntrinsics(request, context);
  if (k == "frame") return PlanFrame(request, context);
  if (k == "verify") return PlanVerify(request, context);
  if (k == "camera") return PlanCamera(request, context);
  return Fail("option \"kind\": unknown kind \"" + k +
              "\" (one of wand, frame, pivot, verify, intrinsics, camera)");
}

// The world frame from a frame (or L-shaped ground plane) capture, re-
// expressing the wand-solved calibration in force (calib frame --recording).
Result<JobOutput> SolveWorldFrame(JobContext& context, const FrameSolveRequest& request) {
  auto frames = LoadRecording(context, request.recording);
  if (!frames.ok()) return frames.error();
  calib::FrameCaptureOptions options;
  options.progress = context.ProgressFunction();
  core::PointSet frame = request.frame;
  const bool ground = request.ground_plane.is_object();
  if (ground) {
    auto plane = calib::ParseGroundPlane(request.ground_plane.dump(), "ground_plane");
    if (!plane.ok()) return Fail("option \"ground_plane\": " + plane.error().message);
    frame = plane->Frame();
    options.ground_plane = true;
  }
  auto result = calib::CalibrateWorldFromRecording(*frames, request.calibration, frame, options);
  if (!result.ok()) return result.error();
  constexpr double kMaxAlignmentRmsMm = 1.0;
  JobOutput out;
  out.card =
      calib::WorldFrameCard({calib::CardInputFile("recording", request.recording),
                             calib::CardInput{"calibration", "in force", ""},
                             calib::CardInput{ground ? "ground-plane" : "frame", "request", ""}},
                            frame, ground, kMaxAlignmentRmsMm, *result);
  json missing = result->missing_ids;
  out.result = {{"stills_used", result->stills_used},
                {"alignment_rms_mm", result->alignment_rms_mm},
                {"frame_scale", result->frame_scale},
                {"points_labelled", result->points_in_old_world.size()},
                {"missing_ids", missing},
                {"extra_blobs", result->extra_blobs}};
  out.output_name = "calibration.json";
  out.output_contents = core::EncodeCalibration(result->calibration);
  out.calibration = result->calibration;
  out.derived_from = request.calibration;
  return out;
}

namespace {

// The frame period of a recording's slowest camera (the median interval
// between its capture times, robust to dropped frames); nullopt when no
// camera has a few frames.
std::optional<double> SlowestFramePeriodMs(const std::vector<core::FrameMessage>& frames) {
  std::map<std::string, std::vector<int64_t>> times;
  for (const auto& f : frames) times[f.camera].push_back(f.t_us);
  std::optional<double> slowest;
  for (auto& [camera, t] : times) {
    if (t.size() < 4) continue;
    std::sort(t.begin(), t.end());
    std::vector<int64_t> intervals;
    for (size_t i = 1; i < t.size(); ++i) intervals.push_back(t[i] - t[i - 1]);
    std::nth_element(intervals.begin(), intervals.begin() + intervals.size() / 2, intervals.end());
    const double ms = static_cast<double>(intervals[intervals.size() / 2]) * 1e-3;
    if (ms > 0 && (!slowest || ms > *slowest)) slowest = ms;
  }
  return slowest;
}

// One verification test's measurement from its recording, or why it was not
// run; the recording's frame period goes to `periods_ms`.
template <typename T, typename F>
std::optional<core::Result<T>> Measure(JobContext& context, const VerifySolveRequest& request,
                                       const char* test, std::vector<double>& periods_ms,
                                       F&& measure) {
  auto it = request.recordings.find(test);
  if (it == request.recordings.end()) return std::nullopt;
  auto frames = LoadRecording(context, it->second);
  if (!frames.ok()) return core::Result<T>(frames.error());
  if (auto period = SlowestFramePeriodMs(*frames)) periods_ms.push_back(*period);
  return core::Result<T>(measure(*frames));
}

// The capture-to-pose latencies the capture service kept beside each
// recording (<id>.latency.json, CaptureService::OnPose), pooled; an error
// saying why when there are none.
core::Result<calib::LatencyResult> PoseLatencies(JobContext& context,
                                                 const VerifySolveRequest& request) {
  constexpr size_t kMaxLatencyFileBytes = size_t{8} << 20;
  std::vector<int64_t> all, server;
  std::vector<std::string> missing;
  for (const auto& [test, recording] : request.recordings) {
    fs::path path = recording;
    path.replace_extension(".latency.json");
    auto text = core::ReadTextFile(path, kMaxLatencyFileBytes);
    const json doc = text.ok() ? json::parse(*text, nullptr, false) : json();
    if (!doc.is_object() || !doc.contains("latencies_us") || !doc["latencies_us"].is_array()) {
      missing.push_back(test);
      continue;
    }
    for (const auto& v : doc["latencies_us"])
      if (v.is_number_integer()) all.push_back(v.get<int64_t>());
    // Files of older versions lack the server's part: then none is told.
    const json parts = doc.value("server_latencies_us", json::array());
    for (const auto& v : parts)
      if (v.is_number_integer()) server.push_back(v.get<int64_t>());
  }
  context.Progress("latency: " + std::to_string(all.size()) +
                   " visible poses timed while the captures recorded");
  if (all.empty()) {
    return Fail(
        "capture-to-pose latency: not run: no tool pose was produced while the verification "
        "captures recorded" +
        (missing.empty() ? std::string()
                         : " (no latency file beside the " + core::Json(missing).dump() +
                               " recording; captures made before this server version have "
                               "none)"));
  }
  if (server.size() != all.size()) server.clear();
  return calib::SummariseLatency(all, server);
}

}  // namespace

// The on-site tests of thesis chapter 5 on their recordings: jitter at
// rest, the wand length over the volume, repeated touches of one point,
// and the capture-to-pose latency of the poses tracked while they recorded.
Result<JobOutput> SolveVerification(JobContext& context, const VerifySolveRequest& request) {
  const auto tip_path = [&](const std::vector<core::FrameMessage>& frames) {
    return calib::TipPathFromRecording(frames, request.calibration, request.tool);
  };
  std::vector<double> periods_ms;
  auto jitter =
      Measure<calib::JitterResult>(context, request, "jitter", periods_ms, [&](const auto& frames) {
        auto tip = tip_path(frames);
        return tip.ok() ? calib::MeasureJitter(*tip)
                        : core::Result<calib::JitterResult>(tip.error());
      });
  auto wand = Measure<calib::WandLengthResult>(
      context, request, "wand", periods_ms, [&](const auto& frames) {
        calib::WandOptions options;
        options.wand_length_mm = request.wand_length_mm;
        auto lengths = calib::WandLengthsFromRecording(frames, request.calibration, options);
        return lengths.ok() ? calib::MeasureWandLength(*lengths, request.wand_length_mm)
                            : core::Result<calib::WandLengthResult>(lengths.error());
      });
  auto touch = Measure<calib::RepeatabilityResult>(
      context, request, "touch", periods_ms, [&](const auto& frames) {
        auto tip = tip_path(frames);
        return tip.ok() ? calib::MeasureRepeatability(*tip)
                        : core::Result<calib::RepeatabilityResult>(tip.error());
      });
  auto latency = PoseLatencies(context, request);
  if (latency.ok() && !periods_ms.empty())
    latency->frame_period_ms = *std::max_element(periods_ms.begin(), periods_ms.end());
  context.CheckCancelled();
  const calib::VerificationReport report =
      calib::BuildVerificationReport(calib::VerificationThresholds{}, jitter ? &*jitter : nullptr,
                                     wand ? &*wand : nullptr, touch ? &*touch : nullptr, &latency);
  JobOutput out;
  out.card.command = "verify";
  out.card.inputs.push_back(InForceInput("calibration", request.calibration_source));
  out.card.inputs.push_back(InForceInput("tool", request.tool_source));
  for (const auto& [test, path] : request.recordings)
    out.card.inputs.push_back(calib::CardInputFile(test, path));
  for (const auto& t : report.tests) out.card.summary.push_back(t.summary);
  out.card.pass = report.pass;
  out.result = calib::VerificationReportToJson(report);
  out.output_name = "verification.json";
  out.output_contents = calib::EncodeVerificationReport(report);
  return out;
}

}  // namespace station::server::setup
