// Blob assignment among several tools sharing colour classes.
#include "server/tracking/multi_tool_estimator.h"

#include <algorithm>
#include <map>
#include <optional>
#include <set>
#include <utility>

#include "core/check.h"

namespace station::server::tracking {
namespace {

// No tool marker has id 0 (tool files take 1..255): a claimed blob keeps its
// index in the frame, so the blob indices of earlier tries stay valid.
constexpr int kClaimedId = 0;

using Try = MultiToolEstimator::Try;

// The better of two tries: visible first, then more markers, then lower RMS.
bool BetterTry(const Try& a, const Try& b) {
  if (a.pose.visible != b.pose.visible) return a.pose.visible;
  if (a.pose.marker_ids.size() != b.pose.marker_ids.size())
    return a.pose.marker_ids.size() > b.pose.marker_ids.size();
  return a.pose.rms_mm < b.pose.rms_mm;
}

bool UsesAny(const EstimateDetails& d, const std::set<std::pair<size_t, size_t>>& claimed) {
  return std::any_of(d.used_blobs.begin(), d.used_blobs.end(),
                     [&](const auto& blob) { return claimed.count(blob) > 0; });
}

// Blobs this near (px) to where a tool's marker of their id was at its last
// pose are its candidates first: ten times a fast hand's motion between two
// frames at 30 Hz (150 mm/s moves a marker ~5 mm, a few pixels at 1 m).
constexpr double kNearLastPosePx = 30.0;
// A last pose older than this predicts nothing (the tool left the view).
constexpr int64_t kLastPoseMaxAgeUs = 250'000;

// `set` with only the blobs within kNearLastPosePx of the projection of the
// tool's same-id marker at `world_from_tool` (the others read as claimed, so
// blob indices stay valid); *paired: the marker ids kept in two or more
// cameras, which a good fit on this set uses.
FrameSet NearPose(const FrameSet& set, const std::vector<core::Camera>& cameras,
                  const core::ToolDefinition& tool, const core::RigidTransform& world_from_tool,
                  size_t* paired) {
  FrameSet near = set;
  std::map<int, int> cameras_per_id;
  for (auto& f : near.frames) {
    std::map<int, std::optional<Eigen::Vector2d>> predicted;
    for (const auto& [id, p] : tool.markers_in_tool) {
      if (f.camera_index < cameras.size())
        predicted[id] = cameras[f.camera_index].Project(world_from_tool * p);
    }
    std::set<int> kept;
    for (auto& blob : f.frame.markers) {
      const auto it = predicted.find(blob.id);
      const bool near_marker =
          it != predicted.end() && it->second &&
          (*it->second - Eigen::Vector2d(blob.u, blob.v)).norm() <= kNearLastPosePx;
      if (near_marker) {
        kept.insert(blob.id);
      } else {
        blob.id = kClaimedId;
      }
    }
    for (const int id : kept) ++cameras_per_id[id];
  }
  *paired = static_cast<size_t>(std::count_if(cameras_per_id.begin(), cameras_per_id.end(),
                                              [](const auto& c) { return c.second >= 2; }));
  return near;
}

void Claim(FrameSet& set, const std::vector<std::pair<size_t, size_t>>& blobs) {
  for (const auto& [camera, blob] : blobs) {
    for (auto& f : set.frames) {
      if (f.camera_index == camera && blob < f.frame.markers.size())
        f.frame.markers[blob].id = kClaimedId;
    }
  }
}

}  // namespace

MultiToolEstimator::MultiToolEstimator(std::vector<core::Camera> cameras,
                                       std::vector<core::ToolDefinition> tools,
                                       PoseEstimatorOptions options) {
  STATION_CHECK(!tools.empty(), "multi-tool estimator: no tool");
  estimators_.reserve(tools.size());
  for (auto& tool : tools) estimators_.emplace_back(cameras, std::move(tool), options);
  last_pose_.resize(estimators_.size());
}

std::optional<Try> MultiToolEstimator::NearTry(size_t i, const FrameSet& remaining) const {
  // With tools sharing colours the blobs near the last pose leave about one
  // per marker and camera: one fit instead of every combination of same-id
  // hypotheses. No answer when that fit is refused or leaves out a marker
  // the near blobs could pose.
  const auto& last = last_pose_[i];
  if (!last || remaining.t_us < last->t_us || remaining.t_us - last->t_us > kLastPoseMaxAgeUs)
    return std::nullopt;
  const PoseEstimator& estimator = estimators_[i];
  size_t paired = 0;
  const FrameSet near =
      NearPose(remaining, estimator.cameras(), estimator.tool(), last->world_from_tool, &paired);
  Try out;
  out.pose = estimator.EstimateRaw(near, &out.details);
  if (!out.pose.visible || out.pose.marker_ids.size() < paired) return std::nullopt;
  return out;
}

std::vector<core::ToolDefinition> MultiToolEstimator::tools() const {
  std::vector<core::ToolDefinition> out;
  for (const auto& e : estimators_) out.push_back(e.tool());
  return out;
}

std::vector<core::PoseMessage> MultiToolEstimator::Estimate(const FrameSet& set,
                                                            std::vector<EstimateDetails>* details) {
  const size_t n = estimators_.size();
  last_pose_.resize(n);  // one per estimator, however the tools were added
  std::vector<Try> result(n);
  if (n == 1) {
    result[0].pose = estimators_[0].Estimate(set, &result[0].details);
  } else {
    FrameSet remaining = set;
    std::vector<std::optional<Try>> tries(n);
    std::vector<bool> done(n, false);
    for (size_t round = 0; round < n; ++round) {
      std::optional<size_t> best;
      const auto consider = [&](size_t i) {
        if (tries[i] && (!best || BetterTry(*tries[i], *tries[*best]))) best = i;
      };
      for (size_t i = 0; i < n; ++i) {
        if (done[i]) continue;
        if (!tries[i]) tries[i] = NearTry(i, remaining);
        consider(i);
      }
      // The full search only once no tool is posed near its last pose: by
      // then the others have claimed their blobs, so it has fewer to combine.
      if (!best || !tries[*best]->pose.visible) {
        for (size_t i = 0; i < n; ++i) {
          if (done[i] || tries[i]) continue;
          tries[i].emplace();
          tries[i]->pose = estimators_[i].EstimateRaw(remaining, &tries[i]->details);
          consider(i);
        }
      }
      Try& chosen = *tries[*best];
      done[*best] = true;
      if (chosen.pose.visible) {
        const auto& used = chosen.details.used_blobs;
        Claim(remaining, used);
        const std::set<std::pair<size_t, size_t>> claimed(used.begin(), used.end());
        // A try built on a claimed blob is redone on what is left, and so is
        // a refused one: its reason must speak of the blobs left to it.
        for (size_t i = 0; i < n; ++i) {
          if (!done[i] && tries[i] &&
              (!tries[i]->pose.visible || UsesAny(tries[i]->details, claimed)))
            tries[i].reset();
        }
      }
      result[*best] = std::move(chosen);
    }
    for (size_t i = 0; i < n; ++i) {
      estimators_[i].Commit(result[i].pose);
      if (result[i].pose.visible && result[i].details.world_from_tool)
        last_pose_[i] = LastPose{*result[i].details.world_from_tool, set.t_us};
    }
  }
  std::vector<core::PoseMessage> poses;
  poses.reserve(n);
  if (details) details->clear();
  for (auto& r : result) {
    poses.push_back(std::move(r.pose));
    if (details) details->push_back(std::move(r.details));
  }
  return poses;
}

}  // namespace station::server::tracking
