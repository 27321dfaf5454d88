// The world frame from a recording of the calibration frame (`calib frame
// --recording`): no hand-made pixel files. Every blob seen by >= 2 cameras
// of a wand-solved calibration is matched across cameras and triangulated,
// the triangulated points are labelled by their inter-point distances
// against frame.json, at least `min_stills` still instants are averaged,
// and the calibration is re-expressed in the frame's world by a rigid
// least-squares fit of the averaged points to frame.json (or, as an option,
// the maximum-likelihood alignment of calib/frame_alignment.h). An L-shaped
// three-marker ground-plane square (as OptiTrack's CS-200) is the same
// call with GroundPlane::Frame() and options.ground_plane.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <map>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "calib/bundle_model.h"
#include "core/files.h"
#include "core/protocol.h"
#include "core/result.h"
#include "core/rigid_transform.h"

namespace station::calib {

// The L-shaped ground-plane square: three markers, the corner one the
// origin, one on the long arm along +x, one on the short arm along +y; the
// world's +z is their plane's normal on the cameras' side (x right-handed
// onto y). The marker centres sit `marker_height_mm` above the world's
// z = 0 (the floor the square lies on).
struct GroundPlane {
  int origin_id = 1;
  int x_id = 2;
  int y_id = 3;
  double x_arm_mm = 0.0;  // origin marker to x marker, centre to centre
  double y_arm_mm = 0.0;  // origin marker to y marker
  double marker_height_mm = 0.0;

  core::Status Validate() const;
  // The markers as a frame: origin (0,0,h), x (Lx,0,h), y (0,Ly,h).
  core::PointSet Frame() const;
};

// ground_plane.json: {"origin_id":1,"x_id":2,"y_id":3,"x_arm_mm":250,
// "y_arm_mm":200,"marker_height_mm":0}; ids default to 1, 2, 3 and the
// height to 0. Errors name `source` and the field.
core::Result<GroundPlane> ParseGroundPlane(std::string_view text, const std::string& source);

// How the averaged triangulated frame points are aligned to frame.json.
enum class FrameAlignmentMethod {
  // Rigid least squares of the averaged points onto frame.json (Umeyama
  // 1991 without scale): the estimator when the error is in frame.json's
  // coordinates (a frame measured to +-0.5 mm: isotropic, equal per point)
  // and the averaged points' own is far smaller (30+ stills averaged).
  kRigidLeastSquares,
  // That fit refined on the averaged pixels with frame.json held exact
  // (calib/frame_alignment.h): the estimator when frame.json is exact (a
  // machined frame) and the pixels carry the error. It weighs each point by
  // its pixel information (weak in depth), which a measured frame's
  // isotropic error does not follow: 0.43 mm of tip error where the frame
  // allows 0.28-0.37 mm (docs/calibration.md).
  kMaximumLikelihood,
};

// "rigid" or "ml"; error names the known ones.
core::Result<FrameAlignmentMethod> ParseFrameAlignmentMethod(std::string_view name);

struct FrameCaptureOptions {
  int min_stills = 30;                 // still capture instants averaged
  double max_match_error_px = 2.0;     // reprojection error of a cross-camera match
  double distance_tolerance_mm = 2.0;  // inter-point distances vs frame.json
  double max_motion_mm = 1.0;          // a still instant: every point this near its median
  // Frames of different cameras within this of each other are one capture
  // instant; 0 = half the reference camera's median frame period.
  int64_t pair_tolerance_us = 0;
  // The frame markers' id (colour) in the frame messages; -1: every blob.
  // Either way only blobs of the same id are matched across cameras.
  int marker_id = -1;
  // `frame` is GroundPlane::Frame(): origin and axes set from the 3 points
  // (no least-squares fit), the cameras on its +z side.
  bool ground_plane = false;
  FrameAlignmentMethod alignment = FrameAlignmentMethod::kRigidLeastSquares;
  double huber_px = 1.0;  // loss scale of the maximum-likelihood alignment
  int max_iterations = 100;
  std::function<void(const std::string&)> progress;

  core::Status Validate() const;
};

// One labelling of triangulated points against a frame.
struct FrameLabelling {
  std::map<int, size_t> point_of_id;  // frame id -> index into the points
  std::vector<int> missing_ids;       // frame ids without a point
  int extra_points = 0;               // points that are no frame point
  double rms_mm = 0.0;                // rigid-fit residual of the labelled points
};

// Labels `points` (any order, possibly with extra points and with frame
// points missing) by their inter-point distances: every triangle of points
// whose sides match a frame triangle within `tolerance_mm` proposes a rigid
// alignment, which labels every point within the tolerance; the labelling
// with most points wins. When `above` is given (e.g. the cameras' mean
// centre, in the points' coordinates), labellings that put it at z <= 0 of
// the frame are dropped (a planar frame's mirror labelling). Errors: fewer
// than `min_points` labelled, and "labelling is ambiguous: ..." when two
// different labellings match as many points.
core::Result<FrameLabelling> LabelFramePoints(const std::vector<Eigen::Vector3d>& points,
                                              const core::PointSet& frame, double tolerance_mm,
                                              int min_points,
                                              const std::optional<Eigen::Vector3d>& above = {});

struct FrameCaptureResult {
  core::Calibration calibration;  // world = the frame's
  core::RigidTransform world_from_old;
  std::map<int, Eigen::Vector3d> points_in_old_world;  // averaged, by frame id
  std::map<int, double> point_sd_mm;                   // RMS spread of the stills about the mean
  std::map<int, double> point_error_mm;                // |world_from_old * p - frame.json|
  int instants = 0;                                    // capture instants in the recording
  int labelled_instants = 0;                           // with the frame labelled
  int stills_used = 0;
  double alignment_rms_mm = 0.0;  // over the labelled points
  double frame_scale = 1.0;       // similarity scale frame/calibration (1 = agree)
  std::vector<int> missing_ids;
  int extra_blobs = 0;  // median over the stills of triangulated points that are no frame point
  FrameAlignmentMethod alignment = FrameAlignmentMethod::kRigidLeastSquares;  // the one used
  SolverSummary refinement;  // the maximum-likelihood alignment (none when not asked for)
};

// See the file comment. `calibration`: every camera with a lens model (wand
// solved), in any world. Errors (one line): one camera only, frames of a
// camera not in the calibration, fewer than options.min_stills still
// instants, the frame moving throughout, an ambiguous labelling, too few
// frame points labelled (< 3 for a ground plane, < 4 otherwise).
core::Result<FrameCaptureResult> CalibrateWorldFromRecording(
    const std::vector<core::FrameMessage>& frames, const core::Calibration& calibration,
    const core::PointSet& frame, const FrameCaptureOptions& options);

}  // namespace station::calib
