// Hooks an IgtlServer onto the station server: every live pose is offered to
// it with the tip offset of the tool in force.
#pragma once

#include "server/igtl/igtl_server.h"
#include "server/station_server.h"

namespace station::server::igtl {

// Before station.Start(). `igtl` must outlive `station`'s tracking thread.
// The pose observer runs on the tracking thread and only posts to `igtl`.
void StreamPoses(StationServer& station, IgtlServer& igtl);

}  // namespace station::server::igtl
