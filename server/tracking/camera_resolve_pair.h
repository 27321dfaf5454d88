// The one-camera re-solve on a 2-camera rig: the other camera alone
// triangulates nothing, so each instant's tool pose comes from that camera's
// view of the tool's known markers (monocular PnP), and a joint adjustment
// of the bumped camera's pose and every instant's tool pose, with the
// reference camera and the tool's geometry held, undoes the monocular
// poses' depth error (the bumped camera sees it from the side).
#pragma once

#include <Eigen/Core>
#include <map>
#include <vector>

#include "core/camera.h"
#include "core/result.h"
#include "core/rigid_fit.h"
#include "server/tracking/camera_resolve.h"

namespace station::server::tracking {

// The pose of `camera` from instants seen by it and by `reference` (the
// calibration's only other camera), both full lens models. An instant
// counts when the reference saw >= 4 of the tool's markers (the PnP) and
// the camera >= 1. Steps: the tool pose per instant from the reference
// (PoseToolMonocular; of two candidates the one the camera's first solve
// sees best); the camera by ResolveCameraPose on those; then Ceres over the
// camera pose and the tool poses on both cameras' reprojection errors
// (Huber, options.pose.huber_px). rms_after_px is the camera's RMS under
// the adjusted poses. Errors: as ResolveCameraPose, and too few instants
// the reference can pose.
core::Result<CameraResolveResult> ResolveCameraPoseFromPair(
    const core::Camera& camera, const core::Camera& reference, const core::ToolDefinition& tool,
    const std::vector<PairSighting>& sightings, const CameraResolveOptions& options = {});

// The tool's candidate poses in the world from one camera's raw centroids
// of >= 4 of its markers, best fit first: IPPE's two for markers in one
// plane (the probe's; a view cannot tell them apart well), else SQPnP's
// one (calib::EstimateCameraPose wants 6 points off one plane).
core::Result<std::vector<core::RigidTransform>> PoseToolMonocular(
    const core::Camera& camera, const core::ToolDefinition& tool,
    const std::map<int, Eigen::Vector2d>& raw_px);

}  // namespace station::server::tracking
