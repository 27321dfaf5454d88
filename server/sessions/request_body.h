// Small request parsers the REST handlers of sessions, accounts and trainees
// share: a JSON body, its string fields, and the {id} of a route.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <variant>

#include "server/net/router.h"

namespace station::server::sessions {

// The body as a JSON object (at most 64 KiB), or the 400/413 to answer.
std::variant<nlohmann::json, server::net::HttpResponse> JsonBody(
    const server::net::HttpRequest& request);

// A string field: nullopt with `error` set when missing (if required) or of
// another type; nullopt with `error` untouched when absent and optional.
std::optional<std::string> StringField(const nlohmann::json& body, const char* name, bool required,
                                       server::net::HttpResponse* error);

// Ids are positive decimal integers without leading zeros.
std::optional<int64_t> ParseId(const std::string& text);

// The {id} of the route, or the 400 naming `what` ("session", "trainee").
std::variant<int64_t, server::net::HttpResponse> IdParam(const server::net::HttpRequest& request,
                                                         const char* what = "session");

}  // namespace station::server::sessions
