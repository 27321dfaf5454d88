// Several tools at once (spec section 6): tools may share marker ids (an id
// is a colour class), so a frame set's blobs are assigned to tools by
// geometry. Each tool keeps its own PoseEstimator (filter state, gates,
// visibility reason); the tool whose fit is best claims its blobs first.
// Each tool looks for its markers near its last pose first, so shared
// colours cost one fit per tool an instant, not every combination; the
// full search is left for tools not found there, after the others claimed.
#pragma once

#include <cstdint>
#include <optional>
#include <vector>

#include "core/camera.h"
#include "core/protocol.h"
#include "core/rigid_fit.h"
#include "server/tracking/pose_estimator.h"
#include "server/tracking/synchroniser.h"

namespace station::server::tracking {

// Not thread-safe (the filters have state): on the pipeline thread.
class MultiToolEstimator {
 public:
  // Precondition: at least one tool, names unique (ParseToolSet checks both),
  // options.Validate() ok.
  MultiToolEstimator(std::vector<core::Camera> cameras, std::vector<core::ToolDefinition> tools,
                     PoseEstimatorOptions options = {});

  // One pose per tool, in the order of tools(), each with `tool` naming it.
  // Blobs of one camera are never shared by two tools: each round, every
  // tool not yet posed tries the blobs not yet claimed near its last pose
  // (NearTry) and, when no tool is posed that way, all blobs not yet claimed
  // (its epipolar hypotheses among same-id blobs resolved by its own
  // inter-marker distances); the best fit (most markers, then lowest RMS)
  // is kept and claims its blobs, and tools whose try used none of them keep
  // their try (a refused try is redone, so its reason speaks of the blobs
  // left).
  // One tool: exactly PoseEstimator::Estimate. `details`, when given, is
  // filled per tool in the same order.
  std::vector<core::PoseMessage> Estimate(const FrameSet& set,
                                          std::vector<EstimateDetails>* details = nullptr);

  const std::vector<core::Camera>& cameras() const { return estimators_.front().cameras(); }
  std::vector<core::ToolDefinition> tools() const;
  const PoseEstimatorOptions& options() const { return estimators_.front().options(); }

  // One tool's unfiltered try on a set (internal; public for the .cc's helpers).
  struct Try {
    core::PoseMessage pose;
    EstimateDetails details;
  };

 private:
  // Tool i's try on the blobs of `remaining` near its last pose's markers;
  // nullopt without a recent last pose, or when that fit is refused or
  // incomplete (Estimate then searches all of the blobs left).
  std::optional<Try> NearTry(size_t i, const FrameSet& remaining) const;

  // The refined pose of a tool's last visible instant, for TryTool.
  struct LastPose {
    core::RigidTransform world_from_tool;
    int64_t t_us = 0;
  };

  std::vector<PoseEstimator> estimators_;
  std::vector<std::optional<LastPose>> last_pose_;  // as estimators_
};

}  // namespace station::server::tracking
