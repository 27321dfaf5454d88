// Turns one synchronised frame set into a tool pose: undistortion, the choice
// among blobs sharing a marker id, N-view triangulation with outlier-view
// rejection, rigid fit, RMS gate, the maximum-likelihood pose on the
// reprojection error (core::RefinePoseOnReprojection) and
// the One-Euro jitter filter; a refused pose says which gate refused it.
#pragma once

#include <Eigen/Geometry>
#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "core/camera.h"
#include "core/one_euro_filter.h"
#include "core/protocol.h"
#include "core/reprojection_pose.h"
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
  core::ToolFitOptions fit;  // fit.max_rms_mm gates the pose
  // The fitted pose is then refined to the maximum-likelihood pose on the
  // reprojection error of every kept view (core/reprojection_pose.h).
  core::ReprojectionPoseOptions refinement;
  bool filter = true;  // false: raw poses
  // Beta per mm/s: 0.3 keeps the lag of a 150 mm/s motion at ~0.5 mm (0.05
  // lagged ~3 mm) while a still tip's jitter stays well under the raw one's.
  core::OneEuroOptions tip_filter{1.0, 0.3, 1.0};
  core::OneEuroOptions rotation_filter{1.0, 0.5, 1.0};  // beta per rad/s
  // After the tool was lost this long the filter restarts instead of blending.
  int64_t filter_reset_us = 300'000;

  core::Status Validate() const;
};

// One camera's reprojection residual of the refined pose: the RMS (px) over
// its views of the markers the fit used, outlier views included (a bumped
// camera shows here even when triangulation left its views out).
struct CameraResidual {
  int views = 0;  // 0: the camera saw none of them, or the tool was not posed
  double rms_px = 0;
};

// Details of the last estimate, for metrics, the drift watch and tests.
struct EstimateDetails {
  int markers_triangulated = 0;
  int views_rejected = 0;
  std::optional<int> rejected_marker;  // by the rigid fit
  double raw_rms_mm = 0;
  Eigen::Vector3d raw_tip = Eigen::Vector3d::Zero();  // before the filter
  // The refined pose before the filter; set when visible.
  std::optional<core::RigidTransform> world_from_tool;
  // Indexed as cameras(); filled when visible.
  std::vector<CameraResidual> camera_residuals;
  // Marker ids that some camera reported more than once (several blobs).
  int ambiguous_ids = 0;
  // The blobs behind a visible pose: (camera index, index in that camera's
  // frame markers), the kept views of the markers the fit used.
  std::vector<std::pair<size_t, size_t>> used_blobs;
};

// Not thread-safe (the filter has state): one per tool, on the pipeline thread.
class PoseEstimator {
 public:
  // `cameras` indexed as TimedFrame::camera_index. Precondition:
  // options.Validate() ok (checked where the options enter).
  PoseEstimator(std::vector<core::Camera> cameras, core::ToolDefinition tool,
                PoseEstimatorOptions options = {});

  // The pose of the tool at the set's instant (latency_us left 0 for the
  // broadcaster). visible = false when the tool cannot be posed, with
  // `reason` naming the gate that refused it. `markers_seen` holds, for
  // every camera, how many of the tool's marker ids it saw (always filled).
  // A camera reporting several blobs with one id (tools sharing colours,
  // spec section 6): its best 4 by quality are candidates and the views
  // consistent across cameras and with the tool's marker distances win.
  core::PoseMessage Estimate(const FrameSet& set, EstimateDetails* details = nullptr);
  // Estimate in two steps, for several tools that try a set before one
  // claims its blobs: the unfiltered pose (no state changes), then Commit,
  // which filters a visible pose's tip and rotation and updates the state.
  core::PoseMessage EstimateRaw(const FrameSet& set, EstimateDetails* details = nullptr) const;
  void Commit(core::PoseMessage& pose);

  const std::vector<core::Camera>& cameras() const { return cameras_; }
  const core::ToolDefinition& tool() const { return tool_; }
  const PoseEstimatorOptions& options() const { return options_; }

 private:
  struct View {
    size_t camera_index;
    Eigen::Vector2d ideal_px;
    double quality = 0.5;  // the blob's quality; 0.5 when the agent sent none
    size_t blob = 0;       // index in the frame's markers
  };
  // One tool marker in a frame set: its views, the point triangulated from
  // the views kept (outlier views left out); no point: the marker is unusable.
  struct MarkerTrack {
    std::vector<View> views;  // at most one per camera
    std::optional<core::Triangulated> point;
    std::vector<View> kept;  // the views behind `point`
    // Why there is no point: the RMS over the gate (px), or the rays failed.
    std::optional<double> refused_rms_px;
    bool rays_failed = false;  // near-parallel rays or a point behind a camera
    bool ambiguous = false;    // chosen among several blobs of one camera
  };
  using Tracks = std::map<int, MarkerTrack>;  // by marker id
  // Per marker id, per camera index: the candidate views, best quality first.
  using Candidates = std::map<int, std::map<size_t, std::vector<View>>>;
  struct FitChoice;

  // The undistorted candidate views of each tool marker in the set.
  Candidates CollectCandidates(const FrameSet& set) const;
  // Tracks of the unambiguous ids; ambiguous ones get their hypotheses.
  Tracks BuildTracks(const Candidates& candidates, int* rejected_views,
                     std::map<int, std::vector<MarkerTrack>>* hypotheses) const;
  // Consistent tracks of an id some camera saw several times (at most 4,
  // best first), from every pair of candidate views extended to the other
  // cameras' nearest candidates.
  std::vector<MarkerTrack> Hypotheses(const std::map<size_t, std::vector<View>>& per_camera,
                                      std::optional<double>* best_refused_rms_px) const;
  // The hypotheses (one per ambiguous id, or none) whose fit is best.
  FitChoice ChooseAndFit(Tracks& tracks,
                         const std::map<int, std::vector<MarkerTrack>>& hypotheses) const;
  // Why the tool could not be posed from `tracks` (fit: the loose fit) of
  // `set`'s frames.
  std::string Reason(const FrameSet& set, const Candidates& candidates, const Tracks& tracks,
                     const std::optional<core::ToolPose>& loose_fit) const;
  // Per camera residual of the refined pose (EstimateDetails).
  std::vector<CameraResidual> Residuals(const Tracks& tracks, const std::vector<int>& markers,
                                        const core::RigidTransform& world_from_tool) const;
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
