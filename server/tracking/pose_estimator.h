// Turns one synchronised frame set into a tool pose: undistortion, N-view
// triangulation with outlier-view rejection, rigid fit, RMS gate, refinement
// on the reprojection error and the One-Euro jitter filter.
#pragma once

#include <Eigen/Geometry>
#include <cstdint>
#include <map>
#include <optional>
#include <vector>

#include "core/camera.h"
#include "core/one_euro_filter.h"
#include "core/protocol.h"
#include "core/result.h"
#include "core/rigid_fit.h"
#include "core/triangulation.h"
#include "server/tracking/synchroniser.h"

namespace station::server::tracking {

struct PoseEstimatorOptions {
  core::TriangulationOptions triangulation;
  // A view of a marker seen by >= 3 cameras is an outlier when its error
  // against the point triangulated from the other views exceeds
  // max(outlier_factor x median error of those views, outlier_min_px).
  double outlier_factor = 3.0;
  double outlier_min_px = 2.0;
  // Markers whose final reprojection RMS exceeds this are not used: with two
  // views it is the only evidence of a wrong match.
  double max_marker_rms_px = 3.0;
  core::ToolFitOptions fit;                             // fit.max_rms_mm gates the pose
  bool filter = true;                                   // false: raw poses
  core::OneEuroOptions tip_filter{1.0, 0.05, 1.0};      // beta per mm/s
  core::OneEuroOptions rotation_filter{1.0, 0.5, 1.0};  // beta per rad/s
  // After the tool was lost this long the filter restarts instead of blending.
  int64_t filter_reset_us = 300'000;

  core::Status Validate() const;
};

// Details of the last estimate, for metrics and tests.
struct EstimateDetails {
  int markers_triangulated = 0;
  int views_rejected = 0;
  std::optional<int> rejected_marker;  // by the rigid fit
  double raw_rms_mm = 0;
  Eigen::Vector3d raw_tip = Eigen::Vector3d::Zero();  // before the filter
};

// Not thread-safe (the filter has state): one per tool, on the pipeline thread.
class PoseEstimator {
 public:
  // `cameras` indexed as TimedFrame::camera_index. Precondition:
  // options.Validate() ok (checked where the options enter).
  PoseEstimator(std::vector<core::Camera> cameras, core::ToolDefinition tool,
                PoseEstimatorOptions options = {});

  // The pose of the tool at the set's instant (latency_us left 0 for the
  // broadcaster). visible = false when the tool cannot be posed.
  core::PoseMessage Estimate(const FrameSet& set, EstimateDetails* details = nullptr);

  const std::vector<core::Camera>& cameras() const { return cameras_; }
  const core::ToolDefinition& tool() const { return tool_; }
  const PoseEstimatorOptions& options() const { return options_; }

 private:
  struct View {
    size_t camera_index;
    Eigen::Vector2d ideal_px;
  };
  // One tool marker in a frame set: its views, the point triangulated from
  // the views kept (outlier views left out); no point: the marker is unusable.
  struct MarkerTrack {
    // Every undistorted view: at most one per camera, because a frame
    // message holds each marker id once (core/protocol rejects duplicates).
    std::vector<View> views;
    std::optional<core::Triangulated> point;
    std::vector<View> kept;  // the views behind `point`
  };
  using Tracks = std::map<int, MarkerTrack>;  // by marker id

  // The undistorted views of each tool marker in the set.
  Tracks CollectViews(const FrameSet& set) const;
  // Triangulates `track` from its views, rejecting outlier views.
  void TriangulateTrack(MarkerTrack& track, int* rejected_views) const;
  std::optional<core::Triangulated> TriangulateViews(const std::vector<View>& views) const;
  // The pose refined on the reprojection error of the kept views of `markers`.
  core::RigidTransform Refine(const Tracks& tracks, const std::vector<int>& markers,
                              const core::RigidTransform& world_from_tool) const;
  // The One-Euro filter over the tip and rotation (options_.filter).
  void Filter(int64_t t_us, Eigen::Vector3d& tip, Eigen::Quaterniond& rotation);

  std::vector<core::Camera> cameras_;
  core::ToolDefinition tool_;
  PoseEstimatorOptions options_;
  core::OneEuroVectorFilter tip_filter_;
  core::OneEuroRotationFilter rotation_filter_;
  std::optional<int64_t> last_visible_t_us_;
};

}  // namespace station::server::tracking
