// `calib` subcommands: argument parsing (CLI11), file loading, reports.
#include "calib/commands.h"

#include <fmt/core.h>

#include <CLI/CLI.hpp>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "calib/card.h"
#include "calib/frame_calibration.h"
#include "calib/frame_labelling.h"
#include "calib/intrinsics_calibration.h"
#include "calib/pivot_calibration.h"
#include "calib/point_registration.h"
#include "calib/result_cards.h"
#include "calib/wand_calibration.h"
#include "core/files.h"
#include "core/io/file_io.h"
#include "core/protocol.h"

namespace station::calib {
namespace {

using core::Result;
using core::Status;

// The report goes to stdout; progress and errors to stderr so that the
// report can be piped on its own.
void Out(const std::string& line) { std::fprintf(stdout, "%s\n", line.c_str()); }
void Progress(const std::string& line) { std::fprintf(stderr, "  ... %s\n", line.c_str()); }

// Prints the summary lines of the card and writes output + card. The output
// is written first: a card never describes a file that is not there.
Status WriteOutputs(const std::filesystem::path& output, const std::string& contents,
                    CalibrationCard card) {
  STATION_RETURN_IF_ERROR(core::WriteFileAtomic(output, contents));
  card.output = output.string();
  card.created_utc = NowUtcIso8601();
  STATION_RETURN_IF_ERROR(WriteCard(card));
  Out(fmt::format("wrote {} and {}", output.string(), CardPathFor(output).string()));
  return core::OkStatus();
}

// Fails before any work when the output could not be written anyway.
Status CheckOutputFolder(const std::filesystem::path& output) {
  const std::filesystem::path dir = output.has_parent_path() ? output.parent_path() : ".";
  std::error_code ec;
  if (!std::filesystem::is_directory(dir, ec)) {
    return core::Fail("cannot write '" + output.string() + "': folder '" + dir.string() +
                      "' does not exist");
  }
  return core::OkStatus();
}

void AddInput(CalibrationCard& card, const std::string& role, const std::string& path) {
  card.inputs.push_back({role, path, Sha256OfFile(path)});
}

void Emit(CalibrationCard& card, const std::string& line) {
  Out(line);
  card.summary.push_back(line);
}

// The report of a card built by calib/result_cards.h.
void PrintSummary(const CalibrationCard& card) {
  for (const auto& line : card.summary) Out(line);
}

// Loads each of `paths` with `load` (core::LoadPointObservations, ...).
template <typename T>
Result<std::vector<T>> LoadEach(const std::vector<std::string>& paths,
                                Result<T> (*load)(const std::filesystem::path&)) {
  std::vector<T> out;
  for (const auto& path : paths) {
    auto one = load(path);
    if (!one.ok()) return one.error();
    out.push_back(std::move(*one));
  }
  return out;
}

// ---- calib frame ----
struct FrameArgs {
  std::string frame;
  std::vector<std::string> obs;
  std::vector<std::string> intrinsics;
  std::string output;
  FrameCalibrationOptions options;
  // calib frame --recording: the world frame of a wand-solved calibration.
  std::string recording;
  std::string calibration;
  std::string ground_plane;
  FrameCaptureOptions capture;
  std::string alignment = "rigid";  // FrameAlignmentMethod's name
  double max_alignment_rms_mm = 1.0;
};

// The frame (or ground plane) and the recording's options of --recording.
Result<core::PointSet> LoadCaptureFrame(const FrameArgs& args, FrameCaptureOptions* options) {
  if (args.calibration.empty()) return core::Fail("--recording needs --calibration");
  if (!args.obs.empty() || !args.intrinsics.empty())
    return core::Fail("--recording replaces --obs and --intrinsics: give one or the other");
  if (args.frame.empty() == args.ground_plane.empty())
    return core::Fail("--recording needs one of --frame and --ground-plane");
  if (!args.frame.empty()) return core::LoadPointSet(args.frame);
  auto text = core::ReadTextFile(args.ground_plane);
  if (!text.ok()) return text.error();
  auto gp = ParseGroundPlane(*text, args.ground_plane);
  if (!gp.ok()) return gp.error();
  options->ground_plane = true;
  return gp->Frame();
}

Status RunFrameFromRecording(const FrameArgs& args) {
  FrameCaptureOptions options = args.capture;
  options.progress = Progress;
  auto alignment = ParseFrameAlignmentMethod(args.alignment);
  if (!alignment.ok()) return core::Fail("--alignment: " + alignment.error().message);
  options.alignment = *alignment;
  auto frame = LoadCaptureFrame(args, &options);
  if (!frame.ok()) return frame.error();
  auto calibration = core::LoadCalibration(args.calibration);
  if (!calibration.ok()) return calibration.error();
  auto frames = core::LoadFrameRecording(args.recording);
  if (!frames.ok()) return frames.error();
  Progress(args.recording + ": " + std::to_string(frames->size()) + " frame messages");
  auto result = CalibrateWorldFromRecording(*frames, *calibration, *frame, options);
  if (!result.ok()) return result.error();
  const bool ground = !args.ground_plane.empty();
  const CalibrationCard card = WorldFrameCard(
      {CardInputFile("recording", args.recording), CardInputFile("calibration", args.calibration),
       CardInputFile(ground ? "ground-plane" : "frame", ground ? args.ground_plane : args.frame)},
      *frame, ground, args.max_alignment_rms_mm, *result);
  PrintSummary(card);
  return WriteOutputs(args.output, core::EncodeCalibration(result->calibration), card);
}

Status RunFrame(const FrameArgs& args) {
  STATION_RETURN_IF_ERROR(CheckOutputFolder(args.output));
  if (!args.recording.empty()) return RunFrameFromRecording(args);
  if (args.frame.empty() || args.obs.empty())
    return core::Fail("give --frame and --obs files, or --recording with --calibration");
  if (!args.ground_plane.empty() || !args.calibration.empty())
    return core::Fail("--ground-plane and --calibration go with --recording");
  auto frame = core::LoadPointSet(args.frame);
  if (!frame.ok()) return frame.error();
  auto observations = LoadEach(args.obs, core::LoadPointObservations);
  if (!observations.ok()) return observations.error();
  auto intrinsics = LoadEach(args.intrinsics, core::LoadCameraIntrinsics);
  if (!intrinsics.ok()) return intrinsics.error();
  if (!intrinsics->empty() && intrinsics->size() != observations->size()) {
    return core::Fail(std::to_string(observations->size()) + " --obs files but " +
                      std::to_string(intrinsics->size()) +
                      " --intrinsics files: give one per camera or none");
  }
  FrameCalibrationOptions options = args.options;
  options.progress = Progress;
  auto result = CalibrateFromFrame(*frame, *observations, *intrinsics, options);
  if (!result.ok()) return result.error();

  CalibrationCard card;
  card.command = "frame";
  AddInput(card, "frame", args.frame);
  for (const auto& p : args.obs) AddInput(card, "obs", p);
  for (const auto& p : args.intrinsics) AddInput(card, "intrinsics", p);
  Emit(card, fmt::format("calib frame: {} cameras, {} frame points, {}", result->cameras.size(),
                         frame->points.size(),
                         result->used_intrinsics ? "intrinsics + pose refinement (Huber)"
                                                 : "DLT (no lens model)"));
  bool pass = true;
  for (const auto& cam : result->cameras) {
    const bool ok = cam.rms_px <= options.max_rms_px;
    pass = pass && ok;
    card.cameras.push_back({cam.name, cam.rms_px, cam.points, options.max_rms_px, ok});
    std::string line = fmt::format("camera {}: reprojection RMS {:.3f} px ({} points)", cam.name,
                                   cam.rms_px, cam.points);
    if (result->used_intrinsics) {
      line += fmt::format(", refinement {} in {} iterations",
                          cam.refinement.converged ? "converged" : "stopped",
                          cam.refinement.iterations);
    }
    Emit(card, line);
  }
  if (result->point_errors.empty()) {
    Emit(card, "frame point reconstruction error: not available (no point seen by 2 cameras)");
  } else {
    const bool ok = result->reconstruction_rms_mm <= options.max_reconstruction_rms_mm;
    pass = pass && ok;
    Emit(card,
         fmt::format("frame point reconstruction error: RMS {:.3f} mm, max {:.3f} mm ({} points)",
                     result->reconstruction_rms_mm, result->reconstruction_max_mm,
                     result->point_errors.size()));
    for (const auto& e : result->point_errors) {
      Emit(card, fmt::format("  point {}: {:.3f} mm ({} cameras)", e.id, e.error_mm, e.views));
    }
    card.metrics["reconstruction_rms_mm"] = result->reconstruction_rms_mm;
    card.metrics["reconstruction_max_mm"] = result->reconstruction_max_mm;
  }
  card.thresholds["max_rms_px"] = options.max_rms_px;
  card.thresholds["max_reconstruction_rms_mm"] = options.max_reconstruction_rms_mm;
  card.pass = pass;
  Emit(card,
       fmt::format("quality: {} (thresholds: RMS <= {} px, reconstruction RMS <= {} mm)",
                   pass ? "PASS" : "FAIL", options.max_rms_px, options.max_reconstruction_rms_mm));
  return WriteOutputs(args.output, core::EncodeCalibration(result->calibration), card);
}

// ---- calib register ----
struct RegisterArgs {
  std::string ct_points;
  std::string world_points;
  std::string output;
  double max_fre_mm = 2.0;
};

Status RunRegister(const RegisterArgs& args) {
  STATION_RETURN_IF_ERROR(CheckOutputFolder(args.output));
  auto ct = core::LoadPointSet(args.ct_points);
  if (!ct.ok()) return ct.error();
  auto world = core::LoadPointSet(args.world_points);
  if (!world.ok()) return world.error();
  auto result = RegisterPointSets(*ct, *world);
  if (!result.ok()) return result.error();
  const core::Registration& reg = result->registration;

  CalibrationCard card;
  card.command = "register";
  AddInput(card, "ct-points", args.ct_points);
  AddInput(card, "world-points", args.world_points);
  Emit(card,
       fmt::format("calib register: {} points, FRE {:.3f} mm", reg.points.size(), reg.fre_mm));
  double max_error = 0;
  for (const auto& p : reg.points) {
    Emit(card, fmt::format("  point {}: {:.3f} mm", p.id, p.error_mm));
    max_error = std::max(max_error, p.error_mm);
  }
  Emit(card,
       fmt::format("estimated FLE {:.3f} mm; predicted TRE {:.3f} mm at the fiducials' centroid, "
                   "up to {:.3f} mm at a fiducial (Fitzpatrick et al. 1998)",
                   result->fle_estimate_mm, result->predicted_tre_centroid_mm,
                   result->predicted_tre_max_mm));
  card.metrics["fre_mm"] = reg.fre_mm;
  card.metrics["max_point_error_mm"] = max_error;
  card.metrics["fle_estimate_mm"] = result->fle_estimate_mm;
  card.metrics["predicted_tre_centroid_mm"] = result->predicted_tre_centroid_mm;
  card.thresholds["max_fre_mm"] = args.max_fre_mm;
  card.pass = reg.fre_mm <= args.max_fre_mm;
  Emit(card, fmt::format("quality: {} (threshold: FRE <= {} mm)", card.pass ? "PASS" : "FAIL",
                         args.max_fre_mm));
  return WriteOutputs(args.output, core::EncodeRegistration(reg), card);
}

// ---- calib intrinsics ----
struct IntrinsicsArgs {
  std::string images;
  std::string board = "9x6";
  double square_mm = 25.0;
  std::string camera;
  std::string output;
  double max_rms_px = 1.0;
  ChessboardOptions options;
};

Status ParseBoard(const std::string& text, ChessboardOptions* options) {
  const auto x = text.find('x');
  try {
    if (x == std::string::npos) throw std::invalid_argument("no x");
    size_t used_cols = 0, used_rows = 0;
    options->cols = std::stoi(text.substr(0, x), &used_cols);
    options->rows = std::stoi(text.substr(x + 1), &used_rows);
    if (used_cols != x || used_rows != text.size() - x - 1) throw std::invalid_argument("junk");
  } catch (const std::exception&) {
    return core::Fail("--board '" + text + "': expected COLSxROWS inner corners, e.g. 9x6");
  }
  return core::OkStatus();
}

Status RunIntrinsics(const IntrinsicsArgs& args) {
  STATION_RETURN_IF_ERROR(CheckOutputFolder(args.output));
  ChessboardOptions options = args.options;
  STATION_RETURN_IF_ERROR(ParseBoard(args.board, &options));
  options.square_mm = args.square_mm;
  options.progress = Progress;
  if (args.camera.empty() || args.camera.size() > 64)
    return core::Fail("--camera must be 1 to 64 characters");
  const std::vector<std::string> paths = ExpandGlob(args.images);
  if (paths.empty()) return core::Fail("no images match '" + args.images + "'");
  auto result = CalibrateIntrinsicsFromImages(paths, args.camera, options);
  if (!result.ok()) return result.error();

  std::vector<CardInput> inputs;
  for (const auto& p : paths) inputs.push_back(CardInputFile("image", p));
  const CalibrationCard card = IntrinsicsCard(std::move(inputs), args.camera, options, paths.size(),
                                              args.max_rms_px, *result);
  PrintSummary(card);
  return WriteOutputs(args.output, core::EncodeCameraIntrinsics(result->camera), card);
}

// ---- calib wand ----
struct WandArgs {
  std::string recording;
  double wand_length_mm = 0;
  std::string wand_ids = "1,2";
  std::vector<std::string> intrinsics;
  std::string frame;
  std::vector<std::string> obs;
  std::string output;
  WandOptions options;
};

// The wand options of the command line: --wand-length, --wand-ids.
Result<WandOptions> WandOptionsFrom(const WandArgs& args) {
  WandOptions options = args.options;
  options.wand_length_mm = args.wand_length_mm;
  options.progress = Progress;
  const auto comma = args.wand_ids.find(',');
  try {
    if (comma == std::string::npos) throw std::invalid_argument("no comma");
    options.id_a = std::stoi(args.wand_ids.substr(0, comma));
    options.id_b = std::stoi(args.wand_ids.substr(comma + 1));
  } catch (const std::exception&) {
    return core::Fail("--wand-ids '" + args.wand_ids + "': expected two marker ids, e.g. 1,2");
  }
  STATION_RETURN_IF_ERROR(options.Validate());
  return options;
}

// The calibration frame and its observations when --frame and --obs are given.
Result<std::optional<WorldFrameInput>> LoadWorldFrame(const WandArgs& args) {
  if (args.frame.empty() && args.obs.empty()) return std::optional<WorldFrameInput>();
  if (args.frame.empty() || args.obs.empty()) return core::Fail("--frame and --obs go together");
  auto frame = core::LoadPointSet(args.frame);
  if (!frame.ok()) return frame.error();
  auto observations = LoadEach(args.obs, core::LoadPointObservations);
  if (!observations.ok()) return observations.error();
  return std::optional<WorldFrameInput>(WorldFrameInput{*frame, std::move(*observations)});
}

// The inputs of `calib wand`'s card.
std::vector<CardInput> WandInputs(const WandArgs& args, bool world) {
  std::vector<CardInput> inputs{CardInputFile("recording", args.recording)};
  for (const auto& p : args.intrinsics) inputs.push_back(CardInputFile("intrinsics", p));
  if (world) {
    inputs.push_back(CardInputFile("frame", args.frame));
    for (const auto& p : args.obs) inputs.push_back(CardInputFile("obs", p));
  }
  return inputs;
}

Status RunWand(const WandArgs& args) {
  STATION_RETURN_IF_ERROR(CheckOutputFolder(args.output));
  auto options = WandOptionsFrom(args);
  if (!options.ok()) return options.error();
  auto intrinsics = LoadEach(args.intrinsics, core::LoadCameraIntrinsics);
  if (!intrinsics.ok()) return intrinsics.error();
  if (intrinsics->size() < 2)
    return core::Fail("wand calibration needs --intrinsics for at least 2 cameras");
  std::vector<std::string> names;
  for (const auto& in : *intrinsics) names.push_back(in.name);
  auto world = LoadWorldFrame(args);
  if (!world.ok()) return world.error();
  auto frames = core::LoadFrameRecording(args.recording);
  if (!frames.ok()) return frames.error();
  Progress(args.recording + ": " + std::to_string(frames->size()) + " frame messages");
  auto samples = PairWandSamples(*frames, names, *options);
  if (!samples.ok()) return samples.error();
  Progress(std::to_string(samples->size()) + " capture instants with the wand in >= 2 cameras");
  auto result = CalibrateWand(*samples, *intrinsics, *options, *world);
  if (!result.ok()) return result.error();
  const CalibrationCard card =
      WandCard(WandInputs(args, world->has_value()), *options, names.front(), *result);
  PrintSummary(card);
  return WriteOutputs(args.output, core::EncodeCalibration(result->calibration), card);
}

// ---- calib pivot ----
struct PivotArgs {
  std::string recording;
  std::string calibration;
  std::string tool;
  std::string output;
  PivotOptions options;
};

Status RunPivot(const PivotArgs& args) {
  STATION_RETURN_IF_ERROR(CheckOutputFolder(args.output));
  PivotOptions options = args.options;
  options.progress = Progress;
  STATION_RETURN_IF_ERROR(options.Validate());
  auto calibration = core::LoadCalibration(args.calibration);
  if (!calibration.ok()) return calibration.error();
  auto tool = core::LoadTool(args.tool);
  if (!tool.ok()) return tool.error();
  auto frames = core::LoadFrameRecording(args.recording);
  if (!frames.ok()) return frames.error();
  Progress(args.recording + ": " + std::to_string(frames->size()) + " frame messages");
  auto poses = ToolPosesFromRecording(*frames, *calibration, *tool, options);
  if (!poses.ok()) return poses.error();
  auto result = SolvePivot(std::move(*poses), options);
  if (!result.ok()) return result.error();

  const CalibrationCard card =
      PivotCard({CardInputFile("recording", args.recording),
                 CardInputFile("calibration", args.calibration), CardInputFile("tool", args.tool)},
                *tool, options, *result);
  PrintSummary(card);
  core::ToolDefinition calibrated = *tool;
  calibrated.tip_in_tool = result->tip_in_tool;
  return WriteOutputs(args.output, core::EncodeTool(calibrated), card);
}

// ---- the command line ----
CLI::App* AddFrameCommand(CLI::App& app, FrameArgs& args) {
  CLI::App* cmd = app.add_subcommand("frame",
                                     "calibrate each camera from the calibration frame (DLT, "
                                     "or pose + refinement with intrinsics), or, with "
                                     "--recording, set a wand calibration's world frame");
  cmd->add_option("--frame", args.frame, "frame.json: the frame points (world mm)");
  cmd->add_option("--obs", args.obs,
                  "CAMERA.obs.json: one camera's pixels of the frame points (repeat)");
  cmd->add_option("--intrinsics", args.intrinsics,
                  "CAMERA.cam.json: intrinsics, one per --obs camera");
  cmd->add_option("-o,--output,--out", args.output, "calibration.json to write")->required();
  cmd->add_option("--max-rms-px", args.options.max_rms_px, "card threshold on each camera's RMS")
      ->capture_default_str();
  cmd->add_option("--max-reconstruction-mm", args.options.max_reconstruction_rms_mm,
                  "card threshold on the frame points' reconstruction RMS")
      ->capture_default_str();
  cmd->add_option("--recording", args.recording,
                  "frame.jsonl: agent frame messages of the frame (or ground plane) at rest");
  cmd->add_option("--calibration", args.calibration,
                  "calibration.json of the cameras (wand solved) to re-express");
  cmd->add_option("--ground-plane", args.ground_plane,
                  "ground_plane.json: an L-shaped 3-marker square instead of --frame");
  cmd->add_option("--min-stills", args.capture.min_stills, "still instants to average")
      ->capture_default_str();
  cmd->add_option("--max-match-px", args.capture.max_match_error_px,
                  "cross-camera match: largest reprojection error")
      ->capture_default_str();
  cmd->add_option("--distance-tolerance-mm", args.capture.distance_tolerance_mm,
                  "labelling: inter-point distances vs the frame")
      ->capture_default_str();
  cmd->add_option("--max-motion-mm", args.capture.max_motion_mm,
                  "a still instant: the frame moved no more than this from its median")
      ->capture_default_str();
  cmd->add_option("--marker-id", args.capture.marker_id, "the frame markers' id (-1: any)")
      ->capture_default_str();
  cmd->add_option("--pair-tolerance-us", args.capture.pair_tolerance_us,
                  "capture-time pairing tolerance (0: half the frame period)")
      ->capture_default_str();
  cmd->add_option("--alignment", args.alignment,
                  "rigid: least squares of the averaged points onto the frame (a measured "
                  "frame), ml: refined on the pixels, the frame held exact (a machined one)")
      ->capture_default_str();
  cmd->add_option("--max-alignment-mm", args.max_alignment_rms_mm,
                  "card threshold on the alignment RMS (--recording)")
      ->capture_default_str();
  return cmd;
}

CLI::App* AddRegisterCommand(CLI::App& app, RegisterArgs& args) {
  CLI::App* cmd = app.add_subcommand(
      "register", "paired-point registration of CT fiducials to their world positions");
  cmd->add_option("--ct-points", args.ct_points, "points file in CT coordinates (LPS mm)")
      ->required();
  cmd->add_option("--world-points", args.world_points, "the same points in world coordinates (mm)")
      ->required();
  cmd->add_option("-o,--output", args.output, "registration.json to write")->required();
  cmd->add_option("--max-fre-mm", args.max_fre_mm, "card threshold on the FRE")
      ->capture_default_str();
  return cmd;
}

CLI::App* AddIntrinsicsCommand(CLI::App& app, IntrinsicsArgs& args) {
  CLI::App* cmd = app.add_subcommand("intrinsics", "camera intrinsics from chessboard images");
  cmd->add_option("--images", args.images, "glob of the images, quoted: 'DIR/*.png'")->required();
  cmd->add_option("--board", args.board, "inner corners COLSxROWS, e.g. 9x6")->required();
  cmd->add_option("--square", args.square_mm, "square size in mm")->required();
  cmd->add_option("--camera", args.camera, "camera name (as in calibration.json)")->required();
  cmd->add_option("-o,--output", args.output, "NAME.cam.json to write")->required();
  cmd->add_option("--max-rms-px", args.max_rms_px, "card threshold on the RMS")
      ->capture_default_str();
  cmd->add_option("--max-edge-width-px", args.options.max_edge_width_px,
                  "reject boards blurrier than this (cv::estimateChessboardSharpness)")
      ->capture_default_str();
  cmd->add_flag("--fix-aspect-ratio", args.options.fix_aspect_ratio,
                "keep fx/fy fixed (square pixels)");
  cmd->add_option("--min-images", args.options.min_images, "fewest usable images")
      ->capture_default_str();
  return cmd;
}

CLI::App* AddWandCommand(CLI::App& app, WandArgs& args) {
  CLI::App* cmd =
      app.add_subcommand("wand", "camera poses from a two-marker wand waved through the volume");
  cmd->add_option("--recording", args.recording, "wand.jsonl: agent frame messages")->required();
  cmd->add_option("--wand-length", args.wand_length_mm, "distance between the wand's markers, mm")
      ->required();
  cmd->add_option("--wand-ids", args.wand_ids, "the wand's two marker ids")->capture_default_str();
  cmd->add_option("--intrinsics", args.intrinsics,
                  "CAMERA.cam.json per camera; the first is the reference")
      ->required();
  cmd->add_option("--frame", args.frame, "frame.json: sets the world frame (with --obs)");
  cmd->add_option("--obs", args.obs, "CAMERA.obs.json of the frame points (repeat)");
  cmd->add_option("-o,--output", args.output, "calibration.json to write")->required();
  cmd->add_flag("--refine-intrinsics", args.options.refine_intrinsics,
                "also refine K and distortion");
  cmd->add_option("--min-samples", args.options.min_samples, "fewest usable samples")
      ->capture_default_str();
  cmd->add_option("--pair-tolerance-us", args.options.pair_tolerance_us,
                  "capture-time pairing tolerance (0: half the frame period)")
      ->capture_default_str();
  cmd->add_option("--max-rms-px", args.options.max_rms_px, "card threshold")->capture_default_str();
  cmd->add_option("--max-length-sd-mm", args.options.max_length_sd_mm, "card threshold")
      ->capture_default_str();
  cmd->add_option("--min-coverage", args.options.min_coverage,
                  "card threshold (fraction of the cube)")
      ->capture_default_str();
  cmd->add_option("--workspace-mm", args.options.workspace_mm, "edge of the workspace cube")
      ->capture_default_str();
  return cmd;
}

CLI::App* AddPivotCommand(CLI::App& app, PivotArgs& args) {
  CLI::App* cmd = app.add_subcommand("pivot", "tool tip offset from poses pivoting about the tip");
  cmd->add_option("--recording", args.recording, "pivot.jsonl: agent frame messages")->required();
  cmd->add_option("--calibration", args.calibration, "calibration.json of the cameras")->required();
  cmd->add_option("--tool", args.tool, "tool.json: the tool's markers (tip is replaced)")
      ->required();
  cmd->add_option("-o,--output", args.output, "tool.json to write")->required();
  cmd->add_option("--min-poses", args.options.min_poses, "fewest usable poses (>= 10)")
      ->capture_default_str();
  cmd->add_option("--min-rotation-deg", args.options.min_rotation_deg,
                  "smallest rotation spread of the poses")
      ->capture_default_str();
  cmd->add_option("--outlier-factor", args.options.outlier_factor,
                  "drop poses whose residual exceeds this x the median")
      ->capture_default_str();
  cmd->add_option("--pair-tolerance-us", args.options.pair_tolerance_us,
                  "capture-time pairing tolerance (0: half the frame period)")
      ->capture_default_str();
  cmd->add_option("--max-rmse-mm", args.options.max_rmse_mm, "card threshold")
      ->capture_default_str();
  return cmd;
}

}  // namespace

int RunCalibCli(int argc, char** argv) {
  CLI::App app{"calib: camera, tool and registration calibration for the training station"};
  app.require_subcommand(1);
  FrameArgs frame;
  RegisterArgs reg;
  IntrinsicsArgs intr;
  WandArgs wand;
  PivotArgs pivot;
  CLI::App* frame_cmd = AddFrameCommand(app, frame);
  CLI::App* reg_cmd = AddRegisterCommand(app, reg);
  CLI::App* intr_cmd = AddIntrinsicsCommand(app, intr);
  CLI::App* wand_cmd = AddWandCommand(app, wand);
  CLI::App* pivot_cmd = AddPivotCommand(app, pivot);

  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    std::fprintf(stderr, "calib: error: %s (try --help)\n", e.what());
    return 1;
  }

  std::function<Status()> run;
  std::string name;
  if (frame_cmd->parsed()) {
    name = "frame";
    run = [&] { return RunFrame(frame); };
  } else if (intr_cmd->parsed()) {
    name = "intrinsics";
    run = [&] { return RunIntrinsics(intr); };
  } else if (wand_cmd->parsed()) {
    name = "wand";
    run = [&] { return RunWand(wand); };
  } else if (pivot_cmd->parsed()) {
    name = "pivot";
    run = [&] { return RunPivot(pivot); };
  } else if (reg_cmd->parsed()) {
    name = "register";
    run = [&] { return RunRegister(reg); };
  }
  try {
    const Status status = run();
    if (!status.ok()) {
      std::fprintf(stderr, "calib %s: error: %s\n", name.c_str(), status.error().message.c_str());
      return 1;
    }
  } catch (const std::exception& e) {
    // A broken precondition is a bug, but the user still gets one line.
    std::fprintf(stderr, "calib %s: internal error: %s\n", name.c_str(), e.what());
    return 1;
  }
  return 0;
}

}  // namespace station::calib
