// Cards of the wand, pivot and intrinsics results (moved here from the CLI
// so that the server writes the same ones).
#include "calib/result_cards.h"

#include <fmt/core.h>

#include <string>
#include <utility>

namespace station::calib {
namespace {

void Line(CalibrationCard& card, std::string line) { card.summary.push_back(std::move(line)); }

// The wand card's per-camera, length and coverage lines; returns whether
// they pass.
bool WandQualityLines(CalibrationCard& card, const WandOptions& options,
                      const WandCalibrationResult& result) {
  bool pass = true;
  for (const auto& cam : result.cameras) {
    const bool ok = cam.rms_px <= options.max_rms_px;
    pass = pass && ok;
    card.cameras.push_back({cam.name, cam.rms_px, cam.observations, options.max_rms_px, ok});
    Line(card, fmt::format("camera {}: reprojection RMS {:.3f} px ({} observations)", cam.name,
                           cam.rms_px, cam.observations));
  }
  const bool length_ok = result.length_sd_mm <= options.max_length_sd_mm;
  const bool coverage_ok = result.coverage >= options.min_coverage;
  Line(card, fmt::format("wand length error: mean {:+.3f} mm, SD {:.3f} mm",
                         result.length_mean_error_mm, result.length_sd_mm));
  Line(card,
       fmt::format(
           "volume coverage: {:.0f} x {:.0f} x {:.0f} mm bounding box, {:.0f}% of a {} mm cube",
           result.extent_mm.x(), result.extent_mm.y(), result.extent_mm.z(),
           100.0 * result.coverage, options.workspace_mm));
  Line(card, fmt::format("volume coverage: {:.0f}% of the cube's 100 mm voxels visited",
                         100.0 * result.voxel_coverage));
  for (size_t c = 0; c < result.image_coverage.size() && c < result.cameras.size(); ++c) {
    Line(card, fmt::format("camera {}: {:.0f}% of the image's 8x6 cells visited",
                           result.cameras[c].name, 100.0 * result.image_coverage[c]));
    card.metrics["image_coverage_" + result.cameras[c].name] = result.image_coverage[c];
  }
  card.metrics["voxel_coverage"] = result.voxel_coverage;
  return pass && length_ok && coverage_ok;
}

// Parameter SDs, the predicted error at the image corners and the
// parameters held at 0, on the report and the card.
void EmitIntrinsicsQuality(CalibrationCard& card, const IntrinsicsCalibrationResult& r) {
  const IntrinsicsSd& sd = r.sd;
  Line(card, fmt::format("SD: fx {:.2f} fy {:.2f} cx {:.2f} cy {:.2f} px; k1 {:.5f} k2 {:.5f} p1 "
                         "{:.5f} p2 {:.5f} k3 {:.5f}",
                         sd.fx, sd.fy, sd.cx, sd.cy, sd.k1, sd.k2, sd.p1, sd.p2, sd.k3));
  Line(card, fmt::format("predicted error at the image corners (1 sigma): {:.2f} {:.2f} {:.2f} "
                         "{:.2f} px (TL TR BL BR); boards reach {:.0f}% of the corner radius",
                         r.corner_error_px[0], r.corner_error_px[1], r.corner_error_px[2],
                         r.corner_error_px[3], 100.0 * r.corner_reach));
  for (const auto& f : r.fixed_parameters) {
    Line(card, fmt::format("{} fixed at 0: {} (the fix moved the image corners by up to {:.2f} px)",
                           f.name, f.reason, f.corner_shift_px));
    card.metrics["fixed_" + f.name] = 1.0;
  }
  const std::pair<const char*, double> sds[] = {{"fx", sd.fx}, {"fy", sd.fy}, {"cx", sd.cx},
                                                {"cy", sd.cy}, {"k1", sd.k1}, {"k2", sd.k2},
                                                {"p1", sd.p1}, {"p2", sd.p2}, {"k3", sd.k3}};
  for (const auto& [name, v] : sds) card.metrics[std::string("sd_") + name] = v;
  card.metrics["max_corner_error_px"] = r.max_corner_error_px;
  card.metrics["corner_reach"] = r.corner_reach;
}

}  // namespace

CardInput CardInputFile(std::string role, const std::filesystem::path& path) {
  return {std::move(role), path.string(), Sha256OfFile(path)};
}

CalibrationCard WandCard(std::vector<CardInput> inputs, const WandOptions& options,
                         const std::string& reference, const WandCalibrationResult& result) {
  CalibrationCard card;
  card.command = "wand";
  card.inputs = std::move(inputs);
  Line(
      card,
      fmt::format(
          "calib wand: {} cameras, {} samples, wand {} mm (ids {},{}), {} outlier observations "
          "rejected, bundle adjustment {} ({} iterations, RMS {:.3f} -> {:.3f} px)",
          result.cameras.size(), result.samples, options.wand_length_mm, options.id_a, options.id_b,
          result.rejected_observations, result.bundle.converged ? "converged" : "stopped",
          result.bundle.iterations, result.bundle.initial_rms_px, result.bundle.final_rms_px));
  const bool pass = WandQualityLines(card, options, result);
  if (result.world_from_frame) {
    Line(card,
         fmt::format(
             "world frame from the calibration frame: alignment RMS {:.3f} mm, frame/wand scale "
             "{:.5f}",
             result.frame_alignment_rms_mm, result.frame_scale));
    card.metrics["frame_alignment_rms_mm"] = result.frame_alignment_rms_mm;
    card.metrics["frame_scale"] = result.frame_scale;
  } else {
    Line(card, "world frame: camera " + reference);
  }
  card.metrics["samples"] = result.samples;
  card.metrics["length_mean_error_mm"] = result.length_mean_error_mm;
  card.metrics["length_sd_mm"] = result.length_sd_mm;
  card.metrics["coverage"] = result.coverage;
  card.metrics["bundle_final_rms_px"] = result.bundle.final_rms_px;
  card.thresholds["max_rms_px"] = options.max_rms_px;
  card.thresholds["max_length_sd_mm"] = options.max_length_sd_mm;
  card.thresholds["min_coverage"] = options.min_coverage;
  card.pass = pass;
  Line(card, fmt::format(
                 "quality: {} (thresholds: RMS <= {} px, length SD <= {} mm, coverage >= {:.0f}%)",
                 pass ? "PASS" : "FAIL", options.max_rms_px, options.max_length_sd_mm,
                 100.0 * options.min_coverage));
  return card;
}

CalibrationCard PivotCard(std::vector<CardInput> inputs, const core::ToolDefinition& tool,
                          const PivotOptions& options, const PivotResult& result) {
  CalibrationCard card;
  card.command = "pivot";
  card.inputs = std::move(inputs);
  const Eigen::Vector3d& tip = result.tip_in_tool;
  const Eigen::Vector3d& pivot = result.pivot_in_world;
  Line(card, fmt::format("calib pivot: tool {}, {} poses used, {} rejected as outliers, rotation "
                         "spread {:.1f} deg",
                         tool.name, result.poses_used, result.poses_rejected,
                         result.rotation_spread_deg));
  Line(card, fmt::format("tip in tool: ({:.3f}, {:.3f}, {:.3f}) mm (was ({:.3f}, {:.3f}, {:.3f}))",
                         tip.x(), tip.y(), tip.z(), tool.tip_in_tool.x(), tool.tip_in_tool.y(),
                         tool.tip_in_tool.z()));
  Line(card, fmt::format("pivot point in world: ({:.3f}, {:.3f}, {:.3f}) mm", pivot.x(), pivot.y(),
                         pivot.z()));
  Line(card, fmt::format("pivot residual: RMSE {:.3f} mm, max {:.3f} mm", result.rmse_mm,
                         result.max_residual_mm));
  card.metrics["rmse_mm"] = result.rmse_mm;
  card.metrics["max_residual_mm"] = result.max_residual_mm;
  card.metrics["poses_used"] = result.poses_used;
  card.metrics["poses_rejected"] = result.poses_rejected;
  card.metrics["rotation_spread_deg"] = result.rotation_spread_deg;
  card.thresholds["max_rmse_mm"] = options.max_rmse_mm;
  card.pass = result.rmse_mm <= options.max_rmse_mm;
  Line(card, fmt::format("quality: {} (threshold: RMSE <= {} mm)", card.pass ? "PASS" : "FAIL",
                         options.max_rmse_mm));
  return card;
}

CalibrationCard IntrinsicsCard(std::vector<CardInput> inputs, const std::string& camera,
                               const ChessboardOptions& options, size_t images_given,
                               double max_rms_px, const IntrinsicsCalibrationResult& result) {
  CalibrationCard card;
  card.command = "intrinsics";
  card.inputs = std::move(inputs);
  const core::Intrinsics& in = result.camera.intrinsics;
  const core::Distortion& d = in.distortion;
  Line(card,
       fmt::format("calib intrinsics: camera {}, {}x{} board, {} mm squares, {} of {} images used",
                   camera, options.cols, options.rows, options.square_mm, result.views.size(),
                   images_given));
  for (const auto& im : result.images) {
    Line(card, im.used ? fmt::format("  {}: {:.3f} px (edge width {:.2f} px)", im.source, im.rms_px,
                                     im.edge_width_px)
                       : fmt::format("  {}: rejected, {}", im.source, im.reason));
  }
  Line(card, fmt::format("K: fx {:.2f} fy {:.2f} cx {:.2f} cy {:.2f} ({}x{} px)", in.K(0, 0),
                         in.K(1, 1), in.K(0, 2), in.K(1, 2), in.width, in.height));
  Line(card, fmt::format("dist: k1 {:.5f} k2 {:.5f} p1 {:.5f} p2 {:.5f} k3 {:.5f}", d.k1, d.k2,
                         d.p1, d.p2, d.k3));
  EmitIntrinsicsQuality(card, result);
  const bool pass = result.rms_px <= max_rms_px;
  card.cameras.push_back(
      {camera, result.rms_px, static_cast<int>(result.views.size()), max_rms_px, pass});
  card.metrics["rms_px"] = result.rms_px;
  card.metrics["images_used"] = static_cast<double>(result.views.size());
  card.metrics["images_rejected"] = static_cast<double>(images_given - result.views.size());
  card.thresholds["max_rms_px"] = max_rms_px;
  card.pass = pass;
  Line(card,
       fmt::format("camera {}: reprojection RMS {:.3f} px; quality: {} (threshold: RMS <= {} px)",
                   camera, result.rms_px, pass ? "PASS" : "FAIL", max_rms_px));
  return card;
}

CalibrationCard WorldFrameCard(std::vector<CardInput> inputs, const core::PointSet& frame,
                               bool ground_plane, double max_alignment_rms_mm,
                               const FrameCaptureResult& result) {
  CalibrationCard card;
  card.command = "frame";
  card.inputs = std::move(inputs);
  Line(card,
       fmt::format("calib frame --recording: {} cameras, {} capture instants, {} labelled, {} "
                   "still instants averaged, {}",
                   result.calibration.cameras.size(), result.instants, result.labelled_instants,
                   result.stills_used,
                   ground_plane ? "ground plane (origin and axes from 3 markers)"
                   : result.alignment == FrameAlignmentMethod::kMaximumLikelihood
                       ? "frame (maximum-likelihood alignment)"
                       : "frame (rigid least-squares alignment)"));
  for (const auto& cam : result.calibration.cameras) {
    card.cameras.push_back({cam.name(), cam.rms_px(), 0, 0.0, true});
  }
  std::string missing;
  for (int id : result.missing_ids) missing += (missing.empty() ? "" : ",") + std::to_string(id);
  Line(card, fmt::format("labelled {} of {} frame points (missing: {}), {} extra blobs",
                         result.points_in_old_world.size(), frame.points.size(),
                         missing.empty() ? "none" : missing, result.extra_blobs));
  for (const auto& [id, e] : result.point_error_mm) {
    Line(card, fmt::format("  point {}: {:.3f} mm from frame.json, still SD {:.3f} mm", id, e,
                           result.point_sd_mm.at(id)));
  }
  Line(card, fmt::format("alignment RMS {:.3f} mm, frame/calibration scale {:.5f}",
                         result.alignment_rms_mm, result.frame_scale));
  card.metrics["alignment_rms_mm"] = result.alignment_rms_mm;
  card.metrics["frame_scale"] = result.frame_scale;
  card.metrics["stills_used"] = result.stills_used;
  card.metrics["points_labelled"] = static_cast<double>(result.points_in_old_world.size());
  card.metrics["points_missing"] = static_cast<double>(result.missing_ids.size());
  card.metrics["extra_blobs"] = result.extra_blobs;
  card.thresholds["max_alignment_rms_mm"] = max_alignment_rms_mm;
  card.pass = result.alignment_rms_mm <= max_alignment_rms_mm;
  Line(card, fmt::format("quality: {} (threshold: alignment RMS <= {} mm)",
                         card.pass ? "PASS" : "FAIL", max_alignment_rms_mm));
  return card;
}

}  // namespace station::calib
