// The pose observer that feeds the OpenIGTLink server.
#include "server/igtl/station_link.h"

namespace station::server::igtl {

void StreamPoses(StationServer& station, IgtlServer& igtl) {
  station.AddPoseObserver([&station, &igtl](const core::PoseMessage& pose) {
    // The pose's own tool gives the tip offset (SetTool may change it live).
    for (const auto& tool : station.tools()) {
      if (tool.name == pose.tool) return igtl.OnPose(pose, tool.tip_in_tool);
    }
    igtl.OnPose(pose, station.tool().tip_in_tool);
  });
}

}  // namespace station::server::igtl
