// The pose observer that feeds the OpenIGTLink server.
#include "server/igtl/station_link.h"

namespace station::server::igtl {

void StreamPoses(StationServer& station, IgtlServer& igtl) {
  station.AddPoseObserver([&station, &igtl](const core::PoseMessage& pose) {
    // The tool in force gives the tip offset (SetTool may change it live).
    igtl.OnPose(pose, station.tool().tip_in_tool);
  });
}

}  // namespace station::server::igtl
