// REST handlers of accounts and trainees: parse the request, call Accounts /
// SessionService, answer their errors through server::net::ErrorResponse.
#include "server/sessions/account_routes.h"

#include "server/sessions/request_body.h"

namespace station::server::sessions {
namespace {

using server::net::ErrorResponse;
using server::net::HttpRequest;
using server::net::HttpResponse;
using server::net::JsonResponse;

HttpResponse NoContent() {
  return HttpResponse{.status = 204, .content_type = "application/json", .body = ""};
}

// Never the password hash.
nlohmann::json UserJson(const Instructor& who) {
  return {{"id", who.id}, {"name", who.name}, {"admin", who.admin}, {"created_us", who.created_us}};
}

// The store's NotFound and Conflict are the client's (404, 409); anything
// else it says is a failure of ours.
HttpResponse StoreError(const core::Error& error) {
  if (error.code == core::ErrorCode::kNotFound || error.code == core::ErrorCode::kConflict ||
      error.code == core::ErrorCode::kInternal) {
    return ErrorResponse(error);
  }
  return ErrorResponse(core::Internal(error.message));
}

HttpResponse ListUsers(Accounts& accounts) {
  auto list = accounts.List();
  if (!list.ok()) return StoreError(list.error());
  nlohmann::json users = nlohmann::json::array();
  for (const Instructor& who : *list) users.push_back(UserJson(who));
  return JsonResponse({{"users", users}});
}

HttpResponse CreateUser(Accounts& accounts, const HttpRequest& request) {
  auto body = JsonBody(request);
  if (auto* error = std::get_if<HttpResponse>(&body)) return *error;
  const auto& json = std::get<nlohmann::json>(body);
  HttpResponse error;
  auto name = StringField(json, "name", true, &error);
  if (!name) return error;
  auto password = StringField(json, "password", true, &error);
  if (!password) return error;
  auto admin = json.find("admin");
  if (admin != json.end() && !admin->is_boolean()) {
    return ErrorResponse(core::Fail("field \"admin\" must be true or false"));
  }
  // Name and password policy failures are 400, a taken name 409.
  auto id = accounts.CreateInstructor(*name, *password, admin != json.end() && admin->get<bool>());
  if (!id.ok()) return ErrorResponse(id.error());
  auto list = accounts.List();
  if (!list.ok()) return StoreError(list.error());
  for (const Instructor& who : *list) {
    if (who.id == *id) return JsonResponse(UserJson(who), 201);
  }
  return ErrorResponse(core::Internal("the new account " + *name + " is not listed"));
}

HttpResponse SetUserPassword(Accounts& accounts, const HttpRequest& request) {
  auto id = IdParam(request, "user");
  if (auto* error = std::get_if<HttpResponse>(&id)) return *error;
  auto body = JsonBody(request);
  if (auto* error = std::get_if<HttpResponse>(&body)) return *error;
  HttpResponse error;
  auto password = StringField(std::get<nlohmann::json>(body), "password", true, &error);
  if (!password) return error;
  if (auto s = accounts.SetPassword(std::get<int64_t>(id), *password); !s.ok()) {
    return ErrorResponse(s.error());
  }
  return NoContent();
}

HttpResponse RemoveUser(Accounts& accounts, const HttpRequest& request) {
  auto id = IdParam(request, "user");
  if (auto* error = std::get_if<HttpResponse>(&id)) return *error;
  if (auto s = accounts.Remove(std::get<int64_t>(id)); !s.ok()) return StoreError(s.error());
  return NoContent();
}

HttpResponse ListTrainees(SessionService& sessions) {
  auto list = sessions.Trainees();
  if (!list.ok()) return ErrorResponse(list.error());
  nlohmann::json out = nlohmann::json::array();
  for (const Trainee& t : *list) {
    out.push_back(
        {{"id", t.id}, {"name", t.name}, {"created_us", t.created_us}, {"sessions", t.sessions}});
  }
  return JsonResponse({{"trainees", out}});
}

HttpResponse RenameTrainee(SessionService& sessions, const HttpRequest& request) {
  auto id = IdParam(request, "trainee");
  if (auto* error = std::get_if<HttpResponse>(&id)) return *error;
  auto body = JsonBody(request);
  if (auto* error = std::get_if<HttpResponse>(&body)) return *error;
  HttpResponse error;
  auto name = StringField(std::get<nlohmann::json>(body), "name", true, &error);
  if (!name) return error;
  if (auto s = sessions.RenameTrainee(std::get<int64_t>(id), *name); !s.ok()) {
    return ErrorResponse(s.error());
  }
  return JsonResponse({{"id", std::get<int64_t>(id)}, {"name", *name}});
}

HttpResponse MergeTrainee(SessionService& sessions, const HttpRequest& request) {
  auto id = IdParam(request, "trainee");
  if (auto* error = std::get_if<HttpResponse>(&id)) return *error;
  auto body = JsonBody(request);
  if (auto* error = std::get_if<HttpResponse>(&body)) return *error;
  const auto& json = std::get<nlohmann::json>(body);
  auto into = json.find("into");
  if (into == json.end() || !into->is_number_integer() || into->get<int64_t>() <= 0) {
    return ErrorResponse(core::Fail("field \"into\" must be the id of the trainee to keep"));
  }
  auto moved = sessions.MergeTrainees(std::get<int64_t>(id), into->get<int64_t>());
  if (!moved.ok()) return ErrorResponse(moved.error());
  return JsonResponse({{"into", into->get<int64_t>()}, {"moved", *moved}});
}

}  // namespace

server::net::RouteHandler WithAdmin(Accounts& accounts, AuthedHandler handler) {
  return WithAuth(
      accounts, [handler = std::move(handler)](const HttpRequest& request, const Instructor& who) {
        if (!who.admin) return ErrorResponse(403, "only an admin may manage accounts");
        return handler(request, who);
      });
}

void AddAccountRoutes(server::net::Router& router, Accounts& accounts, SessionService& sessions) {
  // Each reads the database, account changes also hash with Argon2id.
  const server::net::RouteOptions kDatabase{.blocking = true};
  router.Add("GET", "/api/me",
             WithAuth(accounts, [](const HttpRequest&,
                                   const Instructor& who) { return JsonResponse(UserJson(who)); }),
             kDatabase);
  router.Add("GET", "/api/users",
             WithAdmin(accounts, [&accounts](const HttpRequest&,
                                             const Instructor&) { return ListUsers(accounts); }),
             kDatabase);
  router.Add(
      "POST", "/api/users",
      WithAdmin(accounts, [&accounts](const HttpRequest& r,
                                      const Instructor&) { return CreateUser(accounts, r); }),
      kDatabase);
  router.Add(
      "DELETE", "/api/users/{id}",
      WithAdmin(accounts, [&accounts](const HttpRequest& r,
                                      const Instructor&) { return RemoveUser(accounts, r); }),
      kDatabase);
  router.Add(
      "POST", "/api/users/{id}/password",
      WithAdmin(accounts, [&accounts](const HttpRequest& r,
                                      const Instructor&) { return SetUserPassword(accounts, r); }),
      kDatabase);
  router.Add("GET", "/api/trainees",
             WithAuth(accounts, [&sessions](const HttpRequest&,
                                            const Instructor&) { return ListTrainees(sessions); }),
             kDatabase);
  router.Add(
      "POST", "/api/trainees/{id}/rename",
      WithAuth(accounts, [&sessions](const HttpRequest& r,
                                     const Instructor&) { return RenameTrainee(sessions, r); }),
      kDatabase);
  router.Add(
      "POST", "/api/trainees/{id}/merge",
      WithAuth(accounts, [&sessions](const HttpRequest& r,
                                     const Instructor&) { return MergeTrainee(sessions, r); }),
      kDatabase);
}

}  // namespace station::server::sessions
