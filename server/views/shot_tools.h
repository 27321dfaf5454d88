// The tools a fluoroscopy shot shows: each tool's shaft where its latest
// visible pose put it, kept from the pose stream.
#pragma once

#include <cstdint>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "core/protocol.h"
#include "core/rigid_fit.h"
#include "server/view_provider.h"

namespace station::server::views {

// The shaft of `tool` at `pose` (world_from_tool, tip in the world), or
// nullopt when the tool has no shaft or the pose is not visible.
std::optional<ShotTool> ShotToolAt(const core::ToolDefinition& tool, const core::PoseMessage& pose);

// Thread-safe: Observe on the tracking thread, ShotTools on the worker pool.
class LatestToolPoses {
 public:
  // A tool whose last visible pose is older than `max_age_us` is not in
  // the shot: it left the field (or the cameras lost it). Poses that are
  // not visible in between (a refused instant) do not remove it.
  explicit LatestToolPoses(int64_t max_age_us = 500'000) : max_age_us_(max_age_us) {}
  // `now_us`: a steady clock (core::SteadyNowUs), the same ShotTools gets.
  void Observe(const core::PoseMessage& pose, int64_t now_us);
  // Each of `tools` seen lately, at its latest pose.
  std::vector<ShotTool> ShotTools(const std::vector<core::ToolDefinition>& tools,
                                  int64_t now_us) const;

 private:
  struct Seen {
    core::PoseMessage pose;
    int64_t at_us = 0;
  };
  const int64_t max_age_us_;
  mutable std::mutex mutex_;
  std::map<std::string, Seen> latest_;  // by tool name
};

}  // namespace station::server::views
