// Camera config routes: the body is checked with the agent's own parser
// (pi-agent/marker_config) on top of what the agent reported, so a bad field
// is answered before anything is sent; the agent checks it again.
#include "server/setup/camera_config_routes.h"

#include "pi-agent/marker_config.h"
#include "server/sessions/session_routes.h"
#include "server/setup/route_helpers.h"

namespace station::server::setup {
namespace {

using nlohmann::json;
using server::net::ErrorResponse;
using server::net::HttpRequest;
using server::net::HttpResponse;
using server::net::JsonResponse;
using sessions::Instructor;
using sessions::WithAuth;

constexpr size_t kMaxConfigBody = 64 * 1024;
constexpr std::chrono::milliseconds kAgentAnswerTimeout{5000};

json ConfigJson(const std::string& camera, bool connected, const net::ReportedConfig& r,
                int64_t now_us) {
  return {{"camera", camera},
          {"connected", connected},
          {"persisted", r.persisted},
          {"config", r.config},
          {"age_ms", (now_us - r.reported_us) / 1000}};
}

HttpResponse GetRoute(const CameraConfigHooks& hooks, const std::string& camera) {
  auto reported = hooks.reported(camera);
  if (!reported.ok()) return Answer(reported.error());
  const bool connected = hooks.connected(camera);
  if (!*reported) {
    return ErrorResponse(core::Unavailable(
        connected ? "the agent of camera '" + camera +
                        "' has not reported its marker config (a pi-agent older than the server?)"
                  : "no agent is connected for camera '" + camera + "'"));
  }
  return JsonResponse(ConfigJson(camera, connected, **reported, hooks.steady_now_us()));
}

// The base a partial update applies to: what the agent reported, else the
// agent's defaults.
agent::MarkerConfig BaseFor(const CameraConfigHooks& hooks, const std::string& camera) {
  auto reported = hooks.reported(camera);
  if (reported.ok() && *reported) {
    auto parsed = agent::MarkerConfigFromJson((**reported).config, "reported config");
    if (parsed.ok()) return *parsed;
  }
  return agent::DefaultMarkerConfig();
}

HttpResponse PutRoute(const CameraConfigHooks& hooks, const std::string& camera,
                      const HttpRequest& request) {
  auto parsed_body = JsonBody(request, kMaxConfigBody);
  if (auto* error = std::get_if<HttpResponse>(&parsed_body)) return *error;
  json body = std::get<json>(std::move(parsed_body));
  if (auto known = hooks.reported(camera); !known.ok()) return Answer(known.error());
  body.erase("type");  // the server's to set
  body.erase("request");
  if (auto valid = agent::MarkerConfigFromJson(body, "config", BaseFor(hooks, camera));
      !valid.ok()) {
    return ErrorResponse(422, valid.error().message);
  }
  auto answer = hooks.push(camera, std::move(body));
  if (!answer.ok()) {
    const core::Error& e = answer.error();
    if (e.code != core::ErrorCode::kInvalidArgument) return Answer(e);
    return JsonResponse({{"error", "camera '" + camera + "' rejected the config: " + e.message},
                         {"agent_error", e.message}},
                        422);
  }
  json out = ConfigJson(camera, true, *answer, hooks.steady_now_us());
  out["accepted"] = true;
  return JsonResponse(out);
}

}  // namespace

void AddCameraConfigRoutes(server::net::Router& router, sessions::Accounts& accounts,
                           CameraConfigHooks hooks) {
  // Authentication reads the database and a push waits for the agent: both
  // on the worker pool.
  const server::net::RouteOptions kBlocking{.blocking = true};
  auto shared = std::make_shared<const CameraConfigHooks>(std::move(hooks));
  router.Add("GET", "/api/cameras/{name}/config",
             WithAuth(accounts,
                      [shared](const HttpRequest& r, const Instructor&) {
                        return GetRoute(*shared, r.params.at("name"));
                      }),
             kBlocking);
  router.Add("PUT", "/api/cameras/{name}/config",
             WithAuth(accounts,
                      [shared](const HttpRequest& r, const Instructor&) {
                        return PutRoute(*shared, r.params.at("name"), r);
                      }),
             kBlocking);
}

}  // namespace station::server::setup
