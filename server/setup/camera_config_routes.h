// Colour tuning from the dashboard (issue 14), instructor only:
//   GET /api/cameras/{name}/config  the marker config the camera's agent uses
//   PUT /api/cameras/{name}/config  validate, push to the agent, answer with
//                                   its acceptance or its error
// Answers: 200 {"camera","connected","persisted","config":{"markers",
// "max_per_id"},"age_ms"}; 400 body not JSON; 404 unknown camera; 422 a
// field is wrong (named), by the server's check or the agent's; 503 no
// agent connected, or it did not answer (docs/server.md).
#pragma once

#include <functional>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>

#include "core/result.h"
#include "server/net/agent_configs.h"
#include "server/net/router.h"
#include "server/sessions/accounts.h"

namespace station::server::setup {

// The server's side (StationServer: ReportedConfig, AgentConnected,
// PushConfig); may block, the routes run on the worker pool.
struct CameraConfigHooks {
  // NotFound: unknown camera; nullopt: the agent has reported none.
  std::function<core::Result<std::optional<net::ReportedConfig>>(const std::string& camera)>
      reported;
  std::function<bool(const std::string& camera)> connected;
  std::function<core::Result<net::ReportedConfig>(const std::string& camera, nlohmann::json body)>
      push;
  std::function<int64_t()> steady_now_us;
};

// `accounts` must outlive the router.
void AddCameraConfigRoutes(server::net::Router& router, sessions::Accounts& accounts,
                           CameraConfigHooks hooks);

}  // namespace station::server::setup
