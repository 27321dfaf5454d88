// Blob assignment among several tools sharing colour classes.
#include "server/tracking/multi_tool_estimator.h"

#include <algorithm>
#include <optional>
#include <set>
#include <utility>

#include "core/check.h"

namespace station::server::tracking {
namespace {

// No tool marker has id 0 (tool files take 1..255): a claimed blob keeps its
// index in the frame, so the blob indices of earlier tries stay valid.
constexpr int kClaimedId = 0;

struct Try {
  core::PoseMessage pose;
  EstimateDetails details;
};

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
}

std::vector<core::ToolDefinition> MultiToolEstimator::tools() const {
  std::vector<core::ToolDefinition> out;
  for (const auto& e : estimators_) out.push_back(e.tool());
  return out;
}

std::vector<core::PoseMessage> MultiToolEstimator::Estimate(const FrameSet& set,
                                                            std::vector<EstimateDetails>* details) {
  const size_t n = estimators_.size();
  std::vector<Try> result(n);
  if (n == 1) {
    result[0].pose = estimators_[0].Estimate(set, &result[0].details);
  } else {
    FrameSet remaining = set;
    std::vector<std::optional<Try>> tries(n);
    std::vector<bool> done(n, false);
    for (size_t round = 0; round < n; ++round) {
      std::optional<size_t> best;
      for (size_t i = 0; i < n; ++i) {
        if (done[i]) continue;
        if (!tries[i]) {
          tries[i].emplace();
          tries[i]->pose = estimators_[i].EstimateRaw(remaining, &tries[i]->details);
        }
        if (!best || BetterTry(*tries[i], *tries[*best])) best = i;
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
    for (size_t i = 0; i < n; ++i) estimators_[i].Commit(result[i].pose);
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
