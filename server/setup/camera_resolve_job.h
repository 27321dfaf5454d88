// The re-solve of one camera's pose as a calibration job (issue 13, drift
// watch): `{"kind":"camera","camera":NAME,"seconds":S}` collects live
// sightings of the tracked tool for S seconds through a tap on the tracking
// pipeline (the tool posed by the other cameras, the camera's own centroids),
// solves the camera's pose (tracking::ResolveCameraPose) and yields the
// calibration in force with that camera moved, which accept puts in force
// like any other calibration.
#pragma once

#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>

#include "core/files.h"
#include "core/result.h"
#include "core/rigid_fit.h"
#include "server/setup/calibration_jobs.h"
#include "server/tracking/frame_set_tap.h"
#include "server/tracking/pose_estimator.h"

namespace station::server::setup {

// What the re-solve needs from the running server. Thread-safe hooks.
struct LiveTracking {
  // A tap on the pipeline's frame sets, and taking it off again.
  std::function<std::shared_ptr<tracking::FrameSetTap>()> open_tap;
  std::function<void(const tracking::FrameSetTap*)> close_tap;
  // The pose gates of a calibration (those the pipeline uses with it).
  std::function<tracking::PoseEstimatorOptions(const core::Calibration&)> gates;
  // The calibration in force now (a change during the collection fails the job).
  std::function<core::Calibration()> calibration_in_force;
};

struct CameraResolveRequest {
  std::string camera;
  double seconds = 10.0;           // of collection
  size_t max_sightings = 1000;     // collection ends early with these
  core::Calibration calibration;   // in force when the job was submitted
  std::string calibration_source;  // its file, for the card; "" when none
  core::ToolDefinition tool;       // in force
};

// Checks `request` ({"kind":"camera","camera","seconds"}) against what is in
// force. Errors: kInvalidArgument naming the field or why the camera cannot
// be re-solved (no lens model, fewer than two other cameras); kNotFound for a
// camera the calibration lacks; kUnavailable without live tracking.
core::Result<CameraResolveRequest> ParseCameraResolve(const nlohmann::json& request,
                                                      const core::Calibration& calibration,
                                                      const core::ToolDefinition& tool);

// The job's work: collect, solve, and the result, card and calibration.
// Errors: too few sightings ("wave the tool ..."), a pose that does not
// solve, or a calibration put in force meanwhile.
core::Result<JobOutput> RunCameraResolve(JobContext& context, const CameraResolveRequest& request,
                                         const LiveTracking& live);

}  // namespace station::server::setup
