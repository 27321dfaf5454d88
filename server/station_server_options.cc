// Validation of the station server's options.
#include "server/station_server_options.h"

namespace station::server {

core::Status StationServerOptions::Validate() const {
  if (agent_token.empty()) return core::Fail("the agent token must not be empty");
  if (io_threads < 1 || io_threads > 64) return core::Fail("io threads must be 1..64");
  if (worker_threads < 1 || worker_threads > 64) return core::Fail("worker threads must be 1..64");
  if (live_queue_capacity == 0) return core::Fail("live queue capacity must be > 0");
  if (live_send_buffer_bytes < 0) return core::Fail("live send buffer must be >= 0 bytes");
  if (cameras_period_ms <= 0 || ping_period_ms <= 0) return core::Fail("periods must be > 0 ms");
  if (shutdown_timeout_ms < 0) return core::Fail("shutdown timeout must be >= 0 ms");
  if (!calibration_card.is_null() && !calibration_card.is_object()) {
    return core::Fail("the calibration card must be a JSON object");
  }
  return tracking.Validate();
}

}  // namespace station::server
