// Replaying a recording (*.jsonl, spec section 4: one agent frame message per
// line, cameras mixed, in arrival order) through the live pipeline.
#pragma once

#include <atomic>
#include <cstdint>
#include <vector>

#include "core/protocol.h"
#include "core/result.h"
#include "server/station_server.h"

namespace station::server {

struct ReplaySummary {
  int64_t frames = 0;
  int64_t rejected = 0;  // unknown camera or pixel outside the image
};

// Feeds the frames to `server` as if agents sent them now: at the recorded
// pace (t_us deltas) or, with `fast`, as fast as the pipeline takes them.
// Returns early when `stop` becomes true.
ReplaySummary Replay(const std::vector<core::FrameMessage>& frames, StationServer& server,
                     bool fast, const std::atomic<bool>& stop);

}  // namespace station::server
