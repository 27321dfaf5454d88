// Capture routes: thin HTTP mapping around CaptureService. Field and image
// errors are 422 (the request is well-formed, its content is not).
#include "server/setup/capture_routes.h"

#include "server/net/server_context.h"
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

constexpr size_t kMaxJsonBody = 16 * 1024;

HttpResponse StartRoute(CaptureService& captures, const HttpRequest& request) {
  auto body = JsonBody(request, kMaxJsonBody);
  if (auto* error = std::get_if<HttpResponse>(&body)) return *error;
  auto parsed = ParseCaptureRequest(std::get<json>(body));
  if (!parsed.ok()) return Answer(parsed.error());
  auto started = captures.Start(*parsed);
  if (!started.ok()) return Answer(started.error());
  return JsonResponse(*started, 201);
}

HttpResponse StillRequestRoute(CaptureService& captures, const HttpRequest& request) {
  auto body = JsonBody(request, kMaxJsonBody);
  if (auto* error = std::get_if<HttpResponse>(&body)) return *error;
  const json& j = std::get<json>(body);
  if (!j.contains("camera") || !j["camera"].is_string())
    return ErrorResponse(422, "field \"camera\": expected a camera name");
  const std::string& id = request.params.at("id");
  const std::string camera = j["camera"].get<std::string>();
  auto upload = captures.RequestStill(id, camera);
  if (!upload.ok()) return Answer(upload.error());
  return JsonResponse({{"capture", id}, {"camera", camera}, {"upload", *upload}}, 202);
}

HttpResponse UploadRoute(CaptureService& captures, const HttpRequest& request) {
  // The agents' token, not an instructor's: the agent posts its own frame.
  if (!server::net::TokenMatches(captures.options().agent_token,
                                 server::net::BearerToken(request))) {
    return ErrorResponse(core::Unauthenticated("missing or wrong agent token"));
  }
  if (request.body.size() > captures.options().max_still_bytes) {
    return ErrorResponse(413, "the still is " + std::to_string(request.body.size()) +
                                  " bytes, over the " +
                                  std::to_string(captures.options().max_still_bytes >> 20) +
                                  " MiB limit for one still");
  }
  auto saved = captures.SaveStill(request.params.at("id"), request.params.at("camera"),
                                  request.Header("content-type"), request.body);
  if (!saved.ok()) return Answer(saved.error());
  return JsonResponse({{"still", *saved}}, 201);
}

}  // namespace

void AddCaptureRoutes(server::net::Router& router, sessions::Accounts& accounts,
                      CaptureService& captures) {
  // Authentication reads the database, stop waits for the writer, uploads
  // decode an image: all on the worker pool.
  const server::net::RouteOptions kBlocking{.blocking = true};
  router.Add("POST", "/api/captures",
             WithAuth(accounts, [&captures](const HttpRequest& r,
                                            const Instructor&) { return StartRoute(captures, r); }),
             kBlocking);
  router.Add(
      "GET", "/api/captures",
      WithAuth(accounts, [&captures](const HttpRequest&,
                                     const Instructor&) { return JsonResponse(captures.List()); }),
      kBlocking);
  router.Add("GET", "/api/captures/{id}",
             WithAuth(accounts,
                      [&captures](const HttpRequest& r, const Instructor&) {
                        auto c = captures.Get(r.params.at("id"));
                        return c.ok() ? JsonResponse(*c) : ErrorResponse(c.error());
                      }),
             kBlocking);
  router.Add("POST", "/api/captures/{id}/stop",
             WithAuth(accounts,
                      [&captures](const HttpRequest& r, const Instructor&) {
                        auto c = captures.Stop(r.params.at("id"));
                        return c.ok() ? JsonResponse(*c) : ErrorResponse(c.error());
                      }),
             kBlocking);
  router.Add(
      "POST", "/api/captures/{id}/stills",
      WithAuth(accounts, [&captures](const HttpRequest& r,
                                     const Instructor&) { return StillRequestRoute(captures, r); }),
      kBlocking);
  router.Add(
      "POST", "/api/captures/{id}/stills/{camera}",
      [&captures](const HttpRequest& r) { return UploadRoute(captures, r); }, kBlocking);
}

}  // namespace station::server::setup
