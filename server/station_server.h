// The station server: one port with HTTP (REST, metrics, the web app) and the
// /ws/agent and /ws/live WebSockets, around the tracking pipeline. Beast stays
// behind this header so that its users compile fast.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "core/files.h"
#include "core/protocol.h"
#include "core/result.h"
#include "core/rigid_fit.h"
#include "server/metrics.h"
#include "server/net/router.h"
#include "server/tracking/camera_registry.h"
#include "server/tracking/tracking_pipeline.h"
#include "server/view_provider.h"

namespace station::server {

struct StationServerOptions {
  std::string bind_address = "127.0.0.1";
  uint16_t port = 8080;            // 0: any free port (see StationServer::port())
  int io_threads = 2;              // I/O only; tracking has its own thread
  int worker_threads = 2;          // blocking routes (RouteOptions::blocking)
  std::string agent_token;         // required on /ws/agent
  std::filesystem::path web_root;  // empty: no static files
  TrackingPipelineOptions tracking;
  size_t live_queue_capacity = 8;  // messages per /ws/live client
  // Kernel send buffer of /ws/live sockets. Small, so that a slow client's
  // backlog sits in the bounded queue (where old poses are dropped) rather
  // than in seconds of stale poses inside the kernel. 0: system default.
  int live_send_buffer_bytes = 32 * 1024;
  int64_t cameras_period_ms = 1000;  // `cameras` status broadcast
  int64_t ping_period_ms = 1000;     // ping to each agent
  size_t max_request_body_bytes = size_t{1} << 20;
  int64_t shutdown_timeout_ms = 2000;  // graceful close, then hard stop
  // The calibration card (`*.card.json`, docs/calibration.md) of the loaded
  // calibration, shown in each /api/cameras entry as "calibration_card";
  // null: none.
  nlohmann::json calibration_card;

  core::Status Validate() const;
};

// Called on the tracking thread for every pose after it was broadcast (e.g.
// the session recorder). Must be quick: it delays the next pose.
using PoseObserver = std::function<void(const core::PoseMessage& pose)>;
// Called on an I/O thread for each valid `view` / `shot` from a browser.
using LiveMessageHandler = std::function<void(const core::BrowserMessage& message)>;

class StationServer {
 public:
  // Precondition: options.Validate() ok and the calibration has a camera.
  StationServer(core::Calibration calibration, core::ToolDefinition tool,
                StationServerOptions options);
  ~StationServer();  // Stop()s
  StationServer(const StationServer&) = delete;
  StationServer& operator=(const StationServer&) = delete;

  // Before Start(): routes, hooks and views (they are read-only afterwards).
  Router& router();
  void AddPoseObserver(PoseObserver observer);
  void SetLiveMessageHandler(LiveMessageHandler handler);
  // Registers /api/views* for the provider (the ct module supplies one).
  void SetViewProvider(std::shared_ptr<const ViewProvider> provider);

  // Binds and starts the I/O, worker and tracking threads. Error when the
  // address cannot be bound.
  core::Status Start();
  // Graceful: stop accepting, close frames to every WebSocket, drain the
  // pipeline, wait up to shutdown_timeout_ms, stop. Idempotent.
  void Stop();
  // The bound port (after Start).
  uint16_t port() const;

  // Thread-safe, after Start(). A message to every live client that is never
  // dropped for slow clients (e.g. `{"type":"session",...}` events).
  void BroadcastEvent(std::string json_text);
  // Sends `config` to the agent holding `camera`; false if none is connected.
  bool PushConfig(const std::string& camera, const core::ConfigMessage& config);
  // Feeds a recorded frame as if an agent had sent it now (replay). Error for
  // an unknown camera or a pixel outside its image.
  core::Status FeedFrame(const core::FrameMessage& frame);
  // Replay ended: poses for what is pending, cameras no longer wait.
  void EndFeed();

  const CameraRegistry& cameras() const;
  const Metrics& metrics() const;
  TrackingPipelineStats tracking_stats() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace station::server
