// Tools for fluoroscopy shots from the latest poses.
#include "server/views/shot_tools.h"

namespace station::server::views {

std::optional<ShotTool> ShotToolAt(const core::ToolDefinition& tool,
                                   const core::PoseMessage& pose) {
  if (!pose.visible || !tool.shaft || !(tool.shaft->length_mm > 0) ||
      !(tool.shaft->diameter_mm > 0) || !(tool.shaft->axis.norm() > 0)) {
    return std::nullopt;
  }
  // The shaft starts at the tip (core::ToolShaft), so only its direction
  // needs the rotation.
  return ShotTool{tool.name,
                  pose.tip,
                  (pose.rotation * tool.shaft->axis.normalized()).normalized(),
                  tool.shaft->length_mm,
                  tool.shaft->diameter_mm,
                  tool.material};
}

void LatestToolPoses::Observe(const core::PoseMessage& pose, int64_t now_us) {
  // A pose refused now and then (one camera's frame late, a marker
  // occluded) does not take the tool out of the shot: it is still there.
  if (!pose.visible) return;
  std::lock_guard lock(mutex_);
  latest_[pose.tool] = {pose, now_us};
}

std::vector<ShotTool> LatestToolPoses::ShotTools(const std::vector<core::ToolDefinition>& tools,
                                                 int64_t now_us) const {
  std::vector<ShotTool> out;
  std::lock_guard lock(mutex_);
  for (const auto& tool : tools) {
    const auto it = latest_.find(tool.name);
    if (it == latest_.end() || now_us - it->second.at_us > max_age_us_) continue;
    if (auto shot = ShotToolAt(tool, it->second.pose)) out.push_back(std::move(*shot));
  }
  return out;
}

}  // namespace station::server::views
