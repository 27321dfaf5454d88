// The one-camera re-solve job: live collection through a frame-set tap on
// this (the job's) thread, then the library solve.
#include "server/setup/camera_resolve_job.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>

#include "calib/result_cards.h"
#include "core/io/clock.h"
#include "server/tracking/camera_resolve.h"
#include "server/tracking/drift_watch.h"

namespace station::server::setup {
namespace {

using core::Fail;
using core::Result;
using nlohmann::json;

constexpr double kMaxSeconds = 120.0;
constexpr const char* kHint =
    "wave the tool in view of this camera and the others (on a 2-camera rig all the tool's "
    "markers in view of the other camera)";

std::string Fixed(double v, int decimals) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
  return buf;
}

std::string CameraNames(const core::Calibration& calibration) {
  std::string names;
  for (const auto& c : calibration.cameras) names += (names.empty() ? "" : ", ") + c.name();
  return names;
}

// The set's frames re-indexed by camera name into `calibration` (the one the
// job started with: the pipeline's indices may have changed since).
tracking::FrameSet Reindex(tracking::FrameSet set, const core::Calibration& calibration) {
  tracking::FrameSet out;
  out.t_us = set.t_us;
  out.last_receipt_us = set.last_receipt_us;
  for (auto& f : set.frames) {
    for (size_t i = 0; i < calibration.cameras.size(); ++i) {
      if (calibration.cameras[i].name() != f.frame.camera) continue;
      f.camera_index = i;
      out.frames.push_back(std::move(f));
      break;
    }
  }
  return out;
}

size_t IndexOf(const core::Calibration& calibration, const std::string& camera) {
  for (size_t i = 0; i < calibration.cameras.size(); ++i)
    if (calibration.cameras[i].name() == camera) return i;
  return calibration.cameras.size();
}

// Feeds the collector from the tap for `request.seconds`, with a progress
// line a second. The tap is taken off however this ends (cancel included).
void Collect(JobContext& context, const CameraResolveRequest& request, const LiveTracking& live,
             tracking::CameraResolveCollector& collector) {
  std::shared_ptr<tracking::FrameSetTap> tap = live.open_tap();
  struct Close {
    const LiveTracking& live;
    const tracking::FrameSetTap* tap;
    ~Close() { live.close_tap(tap); }
  } close{live, tap.get()};
  const int64_t start_us = core::SteadyNowUs();
  const auto end_us = start_us + static_cast<int64_t>(request.seconds * 1e6);
  int64_t next_line_us = start_us + 1'000'000;
  int64_t sets = 0;
  for (int64_t now = start_us; now < end_us; now = core::SteadyNowUs()) {
    context.CheckCancelled();
    for (auto& set : tap->Take(std::chrono::milliseconds(100))) {
      ++sets;
      collector.Add(Reindex(std::move(set), request.calibration));
    }
    if (collector.size() >= request.max_sightings) break;
    if (core::SteadyNowUs() >= next_line_us) {
      next_line_us += 1'000'000;
      context.Progress(Fixed(static_cast<double>(core::SteadyNowUs() - start_us) * 1e-6, 0) +
                       " s: " + std::to_string(collector.size()) + " sightings of the tool by " +
                       request.camera + " (" + std::to_string(sets) + " frame sets)");
    }
  }
}

calib::CalibrationCard ResolveCard(const CameraResolveRequest& request,
                                   const tracking::CameraResolveResult& r, size_t sightings,
                                   double old_rms_px) {
  const double threshold = tracking::DriftThresholdPx(old_rms_px);
  calib::CalibrationCard card;
  card.command = "camera";
  card.inputs.push_back(request.calibration_source.empty()
                            ? calib::CardInput{"calibration", "in force", ""}
                            : calib::CardInputFile("calibration", request.calibration_source));
  card.cameras.push_back(
      {request.camera, r.rms_after_px, r.points, threshold, r.rms_after_px <= threshold});
  card.metrics = {{"rms_before_px", r.rms_before_px},
                  {"rms_after_px", r.rms_after_px},
                  {"rotation_change_deg", r.rotation_change_deg},
                  {"centre_change_mm", r.centre_change_mm},
                  {"sightings", static_cast<double>(sightings)},
                  {"points", static_cast<double>(r.points)}};
  card.thresholds = {{"max_rms_after_px", threshold}};
  card.pass = r.rms_after_px <= threshold;
  card.summary = {"camera " + request.camera + " re-solved from " + std::to_string(sightings) +
                      " sightings of the tool (" + std::to_string(r.points) + " marker views)",
                  "reprojection RMS " + Fixed(r.rms_before_px, 2) + " px before, " +
                      Fixed(r.rms_after_px, 2) + " px after (at most " + Fixed(threshold, 2) +
                      " px)",
                  "the camera turned " + Fixed(r.rotation_change_deg, 3) +
                      " deg, its centre moved " + Fixed(r.centre_change_mm, 2) + " mm"};
  return card;
}

}  // namespace

Result<CameraResolveRequest> ParseCameraResolve(const json& request,
                                                const core::Calibration& calibration,
                                                const core::ToolDefinition& tool) {
  for (const auto& [key, value] : request.items()) {
    if (key != "kind" && key != "camera" && key != "seconds")
      return Fail("unknown option \"" + key + "\" for a camera solve");
  }
  auto camera = request.find("camera");
  if (camera == request.end() || !camera->is_string() || camera->get<std::string>().empty())
    return Fail("option \"camera\" must name the camera to re-solve");
  CameraResolveRequest out;
  out.camera = camera->get<std::string>();
  if (auto s = request.find("seconds"); s != request.end()) {
    if (!s->is_number() || !(s->get<double>() > 0) || s->get<double>() > kMaxSeconds)
      return Fail("option \"seconds\" must be a number in (0, " + Fixed(kMaxSeconds, 0) + "]");
    out.seconds = s->get<double>();
  }
  const size_t index = IndexOf(calibration, out.camera);
  if (index == calibration.cameras.size()) {
    return core::NotFound("camera '" + out.camera + "' is not in the calibration in force (" +
                          (calibration.cameras.empty() ? "none" : CameraNames(calibration)) + ")");
  }
  if (calibration.cameras.size() < 2) {
    return Fail("re-solving camera '" + out.camera +
                "' needs another calibrated camera to pose the tool; the calibration in force "
                "has " +
                std::to_string(calibration.cameras.size()));
  }
  if (!calibration.cameras[index].has_model())
    return Fail("camera '" + out.camera + "' has no lens model (a DLT): run the wand step instead");
  out.calibration = calibration;
  out.tool = tool;
  return out;
}

Result<JobOutput> RunCameraResolve(JobContext& context, const CameraResolveRequest& request,
                                   const LiveTracking& live) {
  const size_t index = IndexOf(request.calibration, request.camera);
  tracking::CameraResolveCollector collector(request.calibration.cameras, request.tool, index,
                                             live.gates(request.calibration),
                                             request.max_sightings);
  context.Progress("collecting sightings of the tool by " + request.camera + " for " +
                   Fixed(request.seconds, 0) + " s: " + kHint);
  Collect(context, request, live, collector);
  const size_t sightings = collector.size();
  const tracking::CameraResolveOptions options;
  if (static_cast<int>(sightings) < options.min_sightings) {
    return Fail("camera '" + request.camera + "': " + std::to_string(sightings) +
                " sightings of the tool in " + Fixed(request.seconds, 0) + " s, at least " +
                std::to_string(options.min_sightings) + " are needed: " + kHint);
  }
  context.Progress("solving the pose of " + request.camera + " from " + std::to_string(sightings) +
                   " sightings");
  auto solved = collector.Solve(options);
  if (!solved.ok()) return Fail(solved.error().message + ": " + kHint);
  if (core::EncodeCalibration(live.calibration_in_force()) !=
      core::EncodeCalibration(request.calibration)) {
    return core::Conflict("another calibration was put in force during the re-solve of '" +
                          request.camera + "': run it again");
  }
  core::Calibration calibration = request.calibration;
  const double old_rms = calibration.cameras[index].rms_px();
  // On a 2-camera rig the tool poses come from one camera's view alone
  // (camera_resolve_pair.h): a result over the card's threshold is refused
  // rather than offered.
  if (calibration.cameras.size() == 2 &&
      solved->rms_after_px > tracking::DriftThresholdPx(old_rms)) {
    return Fail("camera '" + request.camera + "': re-solved from the other camera's view alone, " +
                Fixed(solved->rms_after_px, 2) + " px RMS, over the threshold of " +
                Fixed(tracking::DriftThresholdPx(old_rms), 2) +
                " px: show the tool's markers to both cameras at once, or run the wand step");
  }
  calibration.cameras[index] = solved->camera;
  JobOutput out;
  out.card = ResolveCard(request, *solved, sightings, old_rms);
  out.result = {{"camera", request.camera},
                {"sightings", sightings},
                {"points", solved->points},
                {"seconds", request.seconds},
                {"rms_before_px", solved->rms_before_px},
                {"rms_after_px", solved->rms_after_px},
                {"threshold_px", tracking::DriftThresholdPx(old_rms)},
                {"rotation_change_deg", solved->rotation_change_deg},
                {"centre_change_mm", solved->centre_change_mm},
                {"calibration", json::parse(core::EncodeCalibration(calibration))}};
  out.output_name = "calibration.json";
  out.output_contents = core::EncodeCalibration(calibration);
  out.calibration = std::move(calibration);
  out.derived_from = request.calibration;
  return out;
}

}  // namespace station::server::setup
