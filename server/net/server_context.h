// What every connection of the server shares: the registry, pipeline, hub,
// metrics, routes, files and hooks. Plain pointers: the StationServer owns
// them all and outlives its I/O threads.
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "core/protocol.h"
#include "core/result.h"
#include "server/net/agent_configs.h"
#include "server/net/camera_registry.h"
#include "server/net/hub.h"
#include "server/net/metrics.h"
#include "server/net/router.h"
#include "server/net/static_files.h"
#include "server/tracking/tracking_pipeline.h"

namespace boost::asio::ssl {
class context;
}

namespace station::server::net {

// The connection settings of StationServerOptions (same meaning and units),
// copied in by the StationServer so that net/ does not depend on it.
struct ConnectionOptions {
  std::string agent_token;  // required on /ws/agent
  size_t max_request_body_bytes = 0;
  size_t live_queue_capacity = 0;  // messages per /ws/live client
  int live_send_buffer_bytes = 0;  // 0: system default
  int64_t ping_period_ms = 0;      // ping to each agent
  // Browser messages per /ws/live connection: a sustained rate and a burst;
  // beyond them messages are dropped (a page sends one per click or key).
  double live_messages_per_s = 20;
  double live_message_burst = 40;
  // An HTTP request's header and body must arrive within read_timeout_ms
  // (slow-loris), its response leave within write_timeout_ms; a handler's
  // own time counts against neither.
  int64_t read_timeout_ms = 30000;
  int64_t write_timeout_ms = 60000;
  // A refused agent upgrade (wrong token) is answered this late: guessing
  // tokens over the LAN gets slow.
  int64_t failed_upgrade_delay_ms = 1000;
  // Host names (lower case) a request's Host header may carry besides IP
  // literals ("*": any); see HostAllowed.
  std::vector<std::string> allowed_hosts;
};

struct ServerContext {
  ConnectionOptions options;
  CameraRegistry* registry = nullptr;
  tracking::TrackingPipeline* pipeline = nullptr;
  Hub* hub = nullptr;
  AgentConfigs* agent_configs = nullptr;  // the agents' marker configs and pushes
  Metrics* metrics = nullptr;
  const Router* router = nullptr;
  const StaticFiles* files = nullptr;
  // TLS in force: every connection is TLS; null: plain TCP (loopback only).
  std::shared_ptr<boost::asio::ssl::context> tls;
  core::ProtocolLimits limits;
  // Runs a task on the worker pool (blocking routes).
  std::function<void(std::function<void()>)> run_blocking;
  // Browser `view`/`shot` messages, of known views only; may be empty.
  std::function<void(const core::BrowserMessage&)> on_live_message;
  // Whether a view id names one of the server's C-arm views (GET
  // /api/views); empty: no views, every `view`/`shot` is refused.
  std::function<bool(const std::string& view_id)> known_view;
  // Whether a token is an instructor's, valid now (reads the database: call
  // it on the worker pool); empty: no accounts, nobody is an instructor.
  std::function<bool(const std::string& token)> check_instructor_token;
  // The body limit of a request to `target` (path and query); empty: always
  // options.max_request_body_bytes.
  std::function<size_t(std::string_view target)> body_limit_for;
  // The current `cameras` message (sent to a live client when it connects).
  std::function<std::string()> cameras_message;
  // Called for every valid frame of every camera, calibrated or not (set-up
  // captures), on the I/O thread that received it: must be quick.
  std::vector<std::function<void(const std::string& camera, const core::FrameMessage& frame,
                                 int64_t receipt_us)>>
      frame_observers;
};

// Validates a decoded frame against the camera's image size
// and feeds it to the registry and pipeline. The single ingestion path of
// agents and replays.
// `wait_for_room`: block when the tracking queue is full instead of dropping.
core::Status IngestFrame(ServerContext& context, size_t camera, core::FrameMessage frame,
                         int64_t receipt_us, bool wait_for_room = false);

// Constant-time comparison of a presented token with the expected one.
bool TokenMatches(std::string_view expected, std::string_view given);

// The agent token of an upgrade request: `Authorization: Bearer T` (as
// BearerToken reads it) or `?token=T`.
std::string PresentedToken(const HttpRequest& request);

}  // namespace station::server::net
