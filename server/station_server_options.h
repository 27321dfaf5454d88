// The station server's options: what `station-server`'s command line sets,
// validated once where they enter (StationServerOptions::Validate).
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "core/result.h"
#include "server/tracking/tracking_pipeline.h"

namespace station::server {

struct StationServerOptions {
  std::string bind_address = "127.0.0.1";
  uint16_t port = 8080;            // 0: any free port (see StationServer::port())
  int io_threads = 2;              // I/O only; tracking has its own thread
  int worker_threads = 2;          // blocking routes (RouteOptions::blocking)
  std::string agent_token;         // required on /ws/agent
  std::filesystem::path web_root;  // empty: no static files
  tracking::TrackingPipelineOptions tracking;
  size_t live_queue_capacity = 8;  // messages per /ws/live client
  // Kernel send buffer of /ws/live sockets. Small, so that a slow client's
  // backlog sits in the bounded queue (where old poses are dropped) rather
  // than in seconds of stale poses inside the kernel. 0: system default.
  int live_send_buffer_bytes = 32 * 1024;
  int64_t cameras_period_ms = 1000;  // `cameras` status broadcast
  int64_t ping_period_ms = 1000;     // ping to each agent
  // Every route takes at most this; uploads are allowed more per path
  // (StationServer::AllowLargeBodies).
  size_t max_request_body_bytes = size_t{64} << 10;
  // TLS (docs/server.md, "Trust model"): both PEM files, or neither for
  // plain HTTP and WebSockets, which Validate allows on a loopback
  // bind_address only (passwords and tokens would cross the LAN in clear).
  std::filesystem::path tls_cert;
  std::filesystem::path tls_key;
  // Host header names served besides IP literals, "localhost" and this
  // machine's host name (NAME and NAME.local); "*": any (DNS rebinding).
  std::vector<std::string> allowed_hosts;
  size_t max_connections = 512;              // open at once, WebSockets included
  size_t max_connections_per_address = 128;  // from one client address
  int64_t read_timeout_ms = 30000;           // a request's header and body
  int64_t write_timeout_ms = 60000;          // a response, from its first byte
  int64_t failed_upgrade_delay_ms = 1000;    // before answering a wrong agent token
  int64_t shutdown_timeout_ms = 2000;        // graceful close, then hard stop
  // The calibration card (`*.card.json`, docs/calibration.md) of the loaded
  // calibration, shown in each /api/cameras entry as "calibration_card";
  // null: none.
  nlohmann::json calibration_card;

  // The one check of these options and the nested tracking ones (the
  // components they configure take them as valid); the error names the
  // field and why.
  core::Status Validate() const;
};

}  // namespace station::server
