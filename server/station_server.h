// The station server: one port with HTTP (REST, metrics, the web app) and the
// /ws/agent and /ws/live WebSockets, around the tracking pipeline. Beast stays
// behind this header so that its users compile fast.
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "core/files.h"
#include "core/protocol.h"
#include "core/result.h"
#include "core/rigid_fit.h"
#include "server/net/agent_configs.h"
#include "server/net/camera_registry.h"
#include "server/net/metrics.h"
#include "server/net/router.h"
#include "server/station_server_options.h"
#include "server/tracking/tracking_pipeline.h"
#include "server/view_provider.h"

namespace station::server {

// Called on the tracking thread for every pose after it was broadcast (e.g.
// the session recorder). Must be quick: it delays the next pose.
using PoseObserver = std::function<void(const core::PoseMessage& pose)>;
// Called on an I/O thread for each valid `view` / `shot` from a browser.
using LiveMessageHandler = std::function<void(const core::BrowserMessage& message)>;

// Called on an I/O thread for every valid frame of every live camera,
// calibrated or not (set-up captures). Must be quick and thread-safe.
using FrameObserver = std::function<void(const std::string& camera, const core::FrameMessage& frame,
                                         int64_t receipt_us)>;

class StationServer {
 public:
  // Precondition: options.Validate() ok (the caller validated them where they
  // entered; a failure here is a bug). A calibration without cameras starts
  // the server for set-up: agents connect and captures record them, nothing
  // is tracked until SetCalibration.
  StationServer(core::Calibration calibration, core::ToolDefinition tool,
                StationServerOptions options);
  ~StationServer();  // Stop()s
  StationServer(const StationServer&) = delete;
  StationServer& operator=(const StationServer&) = delete;

  // Before Start(): routes, hooks and views (they are read-only afterwards).
  net::Router& router();
  void AddPoseObserver(PoseObserver observer);
  void AddFrameObserver(FrameObserver observer);
  // Requests to paths matching `pattern` (Router syntax, e.g.
  // "/api/captures/{id}/stills/{camera}") may carry bodies up to `bytes`
  // (uploads); every other request max_request_body_bytes.
  void AllowLargeBodies(std::string pattern, size_t bytes);
  void SetLiveMessageHandler(LiveMessageHandler handler);
  // Whether a token is a valid instructor's (the sessions module's
  // accounts; may read a database, it runs on the worker pool). Without
  // one, nobody is an instructor: camera previews are refused and live
  // clients get redacted session events.
  void SetInstructorCheck(std::function<bool(const std::string& token)> check);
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
  // The same for an event with private fields: `full` to live clients that
  // showed an instructor token, `redacted` to the others.
  void BroadcastEvent(std::string full, std::string redacted);
  // Feeds a recorded frame as if an agent had sent it now (replay). Error for
  // an unknown camera or a pixel outside its image.
  core::Status FeedFrame(const core::FrameMessage& frame);
  // Replay ended: poses for what is pending, cameras no longer wait.
  void EndFeed();

  // Thread-safe: puts a calibration in force without a restart (cameras by
  // name; connected agents of cameras it lacks stay connected, untracked).
  // `card`: its calibration card (null: none), shown by /api/cameras.
  // `estimator`: the pose gates that go with it. Error: more cameras than
  // the server takes, a camera without a name.
  core::Status SetCalibration(core::Calibration calibration, nlohmann::json card,
                              tracking::PoseEstimatorOptions estimator);
  // Thread-safe: tracks `tool` from the next frame set on, in place of the
  // tool of its name (else of the first tool).
  void SetTool(core::ToolDefinition tool);
  // Thread-safe: tracks these tools, one pose each per instant (spec section
  // 6). Precondition: at least one, names unique (ParseToolSet checks).
  void SetTools(std::vector<core::ToolDefinition> tools);
  // Thread-safe snapshots of what is in force.
  core::Calibration calibration() const;
  nlohmann::json calibration_card() const;
  core::ToolDefinition tool() const;  // the first tool in force
  std::vector<core::ToolDefinition> tools() const;
  // Thread-safe: a message to the agent of `camera`. NotFound when no agent
  // holds it now.
  core::Status SendToAgent(const std::string& camera, std::string json_text);
  // Thread-safe, blocking (call it on the worker pool): pushes a marker
  // config (`config` message, partial update) to the agent of `camera` and
  // waits for its answer, the config now in force. NotFound: unknown
  // camera; Unavailable: no agent now, or no answer within `timeout`;
  // InvalidArgument: the agent rejected it (its message names the field).
  core::Result<net::ReportedConfig> PushConfig(const std::string& camera, nlohmann::json body,
                                               std::chrono::milliseconds timeout);
  // What the camera's agent last reported (nullopt: none since it
  // connected, or no agent). NotFound: unknown camera.
  core::Result<std::optional<net::ReportedConfig>> ReportedConfig(const std::string& camera) const;
  bool AgentConnected(const std::string& camera) const;

  const net::CameraRegistry& cameras() const;
  // The server's own counters; the pipeline's (frames in, poses out) are in
  // tracking_stats().
  const net::Metrics& metrics() const;
  tracking::TrackingPipelineStats tracking_stats() const;
  // Thread-safe: each camera of the calibration in force as the drift watch
  // sees it (also in GET /api/cameras; changes go out as {"type":"drift"}).
  std::vector<tracking::CameraDrift> drift() const;
  // Thread-safe, any time: the tracking thread offers every frame set to
  // `tap` until it is removed (the re-solve of one camera's pose).
  void AddFrameSetTap(std::shared_ptr<tracking::FrameSetTap> tap);
  void RemoveFrameSetTap(const tracking::FrameSetTap* tap);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace station::server
