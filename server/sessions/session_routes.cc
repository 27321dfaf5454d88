// REST handlers of login and sessions: parse and validate the request, call
// Accounts / SessionService, answer their errors through server::net::ErrorResponse.
#include "server/sessions/session_routes.h"

#include <optional>

#include "server/sessions/account_routes.h"
#include "server/sessions/path_export.h"
#include "server/sessions/request_body.h"

namespace station::server::sessions {
namespace {

using server::net::BearerToken;
using server::net::ErrorResponse;
using server::net::HttpRequest;
using server::net::HttpResponse;
using server::net::JsonResponse;

// Where a login attempt comes from, for the per-address rate limit.
std::string RemoteOf(const HttpRequest& request) { return request.remote_address; }

}  // namespace

server::net::RouteHandler WithAuth(Accounts& accounts, AuthedHandler handler) {
  return [&accounts, handler = std::move(handler)](const HttpRequest& request) {
    const std::string token = BearerToken(request);
    if (token.empty()) {
      return ErrorResponse(core::Unauthenticated(
          "missing \"Authorization: Bearer <token>\"; log in with POST /api/login"));
    }
    auto instructor = accounts.Authenticate(token);
    if (!instructor.ok()) return ErrorResponse(core::Unauthenticated(instructor.error().message));
    return handler(request, *instructor);
  };
}

namespace {

HttpResponse Login(Accounts& accounts, const HttpRequest& request) {
  auto body = JsonBody(request);
  if (auto* error = std::get_if<HttpResponse>(&body)) return *error;
  const auto& json = std::get<nlohmann::json>(body);
  HttpResponse error;
  auto user = StringField(json, "user", true, &error);
  if (!user) return error;
  auto password = StringField(json, "password", true, &error);
  if (!password) return error;
  const LoginResult result = accounts.Login(*user, *password, RemoteOf(request));
  switch (result.kind) {
    case LoginResult::Kind::kOk:
      return JsonResponse({{"token", result.token.token}, {"expires_us", result.token.expires_us}});
    case LoginResult::Kind::kBadCredentials:
      return ErrorResponse(core::Unauthenticated(result.message));
    case LoginResult::Kind::kRateLimited: {
      // 429 with Retry-After is no kind of service error (the request was
      // fine, the address must wait): stated here with its header.
      HttpResponse r = ErrorResponse(429, result.message);
      r.headers.emplace_back("Retry-After", std::to_string(result.retry_after_s));
      return r;
    }
    case LoginResult::Kind::kError:
      break;
  }
  return ErrorResponse(core::Internal(result.message));
}

HttpResponse Create(SessionService& sessions, const HttpRequest& request,
                    const Instructor& instructor) {
  auto body = JsonBody(request);
  if (auto* error = std::get_if<HttpResponse>(&body)) return *error;
  const auto& json = std::get<nlohmann::json>(body);
  HttpResponse error;
  auto trainee = StringField(json, "trainee", true, &error);
  if (!trainee) return error;
  auto task = StringField(json, "task", false, &error);
  if (!task && error.status != 200) return error;
  auto mode_text = StringField(json, "mode", false, &error);
  if (!mode_text && error.status != 200) return error;
  SessionMode mode = SessionMode::kLive;
  if (mode_text) {
    auto parsed = ParseSessionMode(*mode_text);
    if (!parsed)
      return ErrorResponse(core::Fail("field \"mode\" must be \"live\" or \"realistic\""));
    mode = *parsed;
  }
  std::vector<TargetView> target_views;
  if (auto it = json.find("target_views"); it != json.end()) {
    auto parsed = ParseTargetViews(*it);
    if (!parsed.ok()) return ErrorResponse(parsed.error());
    target_views = std::move(parsed).value();
  }
  auto created = sessions.Create(instructor.id, *trainee, task.value_or(""), mode);
  if (!created.ok()) return ErrorResponse(created.error());
  if (target_views.empty()) return JsonResponse(sessions.ToJsonWithLive(created.value()), 201);
  if (auto s = sessions.SetTargetViews(created->id, std::move(target_views)); !s.ok())
    return ErrorResponse(s.error());
  // Read back: the record now holds them.
  auto session = sessions.Get(created->id);
  if (!session.ok()) return ErrorResponse(session.error());
  return JsonResponse(sessions.ToJsonWithLive(session.value()), 201);
}

// PUT /api/sessions/{id}/target_views {"target_views":[...]}: before the stop.
HttpResponse PutTargetViews(SessionService& sessions, const HttpRequest& request) {
  auto id = IdParam(request);
  if (auto* error = std::get_if<HttpResponse>(&id)) return *error;
  auto body = JsonBody(request);
  if (auto* error = std::get_if<HttpResponse>(&body)) return *error;
  const auto& json = std::get<nlohmann::json>(body);
  const auto it = json.find("target_views");
  if (it == json.end()) return ErrorResponse(core::Fail("missing field \"target_views\""));
  auto views = ParseTargetViews(*it);
  if (!views.ok()) return ErrorResponse(views.error());
  if (auto s = sessions.SetTargetViews(std::get<int64_t>(id), std::move(views).value()); !s.ok())
    return ErrorResponse(s.error());
  auto session = sessions.Get(std::get<int64_t>(id));
  if (!session.ok()) return ErrorResponse(session.error());
  return JsonResponse(sessions.ToJsonWithLive(session.value()));
}

HttpResponse PathResponse(SessionService& sessions, const HttpRequest& request, int64_t id,
                          const ToolInForce& tool_in_force) {
  auto format_it = request.query.find("format");
  const std::string format = format_it == request.query.end() ? "json" : format_it->second;
  if (format != "json" && format != "csv" && format != "mha") {
    return ErrorResponse(core::Fail("format must be \"json\", \"csv\" or \"mha\""));
  }
  auto session = sessions.Get(id);
  if (!session.ok()) return ErrorResponse(session.error());
  auto samples = sessions.Path(id);
  if (!samples.ok()) return ErrorResponse(samples.error());
  HttpResponse r;
  if (format == "mha") {
    // A PLUS sequence metafile; Slicer opens it as a sequence by the
    // .seq.mha name.
    const core::ToolDefinition tool = tool_in_force ? tool_in_force() : core::ThesisProbe();
    r.content_type = "application/octet-stream";
    r.body =
        PathToSequenceMetafile(session.value(), samples.value(), {tool.name, tool.tip_in_tool});
    r.headers.emplace_back("Content-Disposition",
                           "attachment; filename=\"session-" + std::to_string(id) + ".seq.mha\"");
  } else if (format == "csv") {
    r.content_type = "text/csv; charset=utf-8";
    r.body = PathToCsv(session.value(), samples.value());
    r.headers.emplace_back("Content-Disposition",
                           "attachment; filename=\"session-" + std::to_string(id) + ".csv\"");
  } else {
    r.body = PathToJson(samples.value());
  }
  return r;
}

// GET /api/sessions; ?station=NAME: one station's sessions of a centre.
HttpResponse List(SessionService& sessions, const HttpRequest& r) {
  SessionFilter filter;
  if (auto it = r.query.find("station"); it != r.query.end()) filter.station = it->second;
  auto list = sessions.List(filter);
  if (!list.ok()) return ErrorResponse(list.error());
  nlohmann::json out = nlohmann::json::array();
  for (const auto& s : list.value()) out.push_back(sessions.ToJsonWithLive(s));
  return JsonResponse(out);
}

HttpResponse StartOrStop(SessionService& sessions, const HttpRequest& r, bool start) {
  auto id = IdParam(r);
  if (auto* error = std::get_if<HttpResponse>(&id)) return *error;
  auto s = start ? sessions.Start(std::get<int64_t>(id)) : sessions.Stop(std::get<int64_t>(id));
  if (!s.ok()) return ErrorResponse(s.error());
  // 202: stopping, its samples wait for the database.
  if (!start && sessions.Stopping(s.value().id)) {
    return JsonResponse(sessions.ToJsonWithLive(s.value()), 202);
  }
  return JsonResponse(SessionService::ToJson(s.value()));
}

}  // namespace

void AddSessionRoutes(server::net::Router& router, Accounts& accounts, SessionService& sessions,
                      ToolInForce tool_in_force) {
  // Everything here waits on the database (commits are fsynced; stop reads
  // every sample for the metrics) or on Argon2id (~0.1 s, 64 MiB per login):
  // all of it runs on the worker pool, never on an I/O thread.
  const server::net::RouteOptions kDatabase{.blocking = true};
  router.Add(
      "POST", "/api/login", [&accounts](const HttpRequest& r) { return Login(accounts, r); },
      kDatabase);
  router.Add(
      "POST", "/api/logout",
      [&accounts](const HttpRequest& r) {
        auto revoked = accounts.Logout(BearerToken(r));
        if (!revoked.ok()) return ErrorResponse(core::Unauthenticated(revoked.error().message));
        return HttpResponse{.status = 204, .content_type = "application/json", .body = ""};
      },
      kDatabase);
  router.Add(
      "POST", "/api/sessions",
      WithAuth(accounts, [&sessions](const HttpRequest& r,
                                     const Instructor& who) { return Create(sessions, r, who); }),
      kDatabase);
  router.Add("GET", "/api/sessions",
             WithAuth(accounts, [&sessions](const HttpRequest& r,
                                            const Instructor&) { return List(sessions, r); }),
             kDatabase);
  router.Add(
      "GET", "/api/sessions/{id}",
      WithAuth(accounts,
               [&sessions](const HttpRequest& r, const Instructor&) {
                 auto id = IdParam(r);
                 if (auto* error = std::get_if<HttpResponse>(&id)) return *error;
                 auto s = sessions.Get(std::get<int64_t>(id));
                 if (!s.ok()) return ErrorResponse(s.error());
                 return JsonResponse(sessions.ToJsonWithLive(s.value(), /*with_setup=*/true));
               }),
      kDatabase);
  for (const char* action : {"start", "stop"}) {
    const bool start = std::string_view(action) == "start";
    router.Add("POST", std::string("/api/sessions/{id}/") + action,
               WithAuth(accounts,
                        [&sessions, start](const HttpRequest& r, const Instructor&) {
                          return StartOrStop(sessions, r, start);
                        }),
               kDatabase);
  }
  router.Add(
      "PUT", "/api/sessions/{id}/target_views",
      WithAuth(accounts, [&sessions](const HttpRequest& r,
                                     const Instructor&) { return PutTargetViews(sessions, r); }),
      kDatabase);
  router.Add("GET", "/api/sessions/{id}/path",
             WithAuth(accounts,
                      [&sessions, tool_in_force](const HttpRequest& r, const Instructor&) {
                        auto id = IdParam(r);
                        if (auto* error = std::get_if<HttpResponse>(&id)) return *error;
                        return PathResponse(sessions, r, std::get<int64_t>(id), tool_in_force);
                      }),
             kDatabase);
  AddAccountRoutes(router, accounts, sessions);
}

}  // namespace station::server::sessions
