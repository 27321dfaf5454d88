// Plain HTTP request/response values for the REST routes, free of Beast so
// that routes (here and in the sessions and views code) compile fast and are
// tested without sockets.
#pragma once

#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "core/result.h"

namespace station::server::net {

struct HttpRequest {
  std::string method;                          // "GET", "POST", ...
  std::string target;                          // as sent: path and query
  std::string path;                            // decoded path without the query
  std::map<std::string, std::string> query;    // decoded
  std::map<std::string, std::string> headers;  // names in lower case
  std::map<std::string, std::string> params;   // from the route pattern, e.g. {id}
  std::string body;
  std::string remote_address;  // the client's IP address (login rate limit); "" if unknown

  // Header value or "" (name in lower case).
  std::string Header(std::string_view name) const;
};

struct HttpResponse {
  int status = 200;
  std::string content_type = "application/json";
  std::string body;
  std::vector<std::pair<std::string, std::string>> headers;
};

// The HTTP status of each kind of error, in one place: invalid argument 400,
// unauthenticated 401, not found 404, conflict 409, internal 500,
// unavailable 503.
int StatusFor(core::ErrorCode code);

// The one place that turns an error into a response: `{"error": message}`
// with StatusFor(error.code); a 401 also names the scheme
// (`WWW-Authenticate: Bearer`, RFC 7235).
HttpResponse ErrorResponse(const core::Error& error);
// The same body with an explicit status, for answers that are no error kind
// of ours (405 method not allowed, 413 too large, 422, 429 rate limited).
HttpResponse ErrorResponse(int status, std::string_view message);
HttpResponse JsonResponse(const nlohmann::json& body, int status = 200);
// 429 with `Retry-After: 1`: a bounded queue was full; try again shortly.
HttpResponse BusyResponse(std::string_view message);

// Splits "a/b?x=1&y=%20" into path and decoded query parameters. False if the
// target is malformed (bad percent escape, NUL, not starting with '/').
bool ParseTarget(std::string_view target, std::string* path,
                 std::map<std::string, std::string>* query);
std::string PercentDecode(std::string_view in, bool* ok, bool plus_is_space);

// The token of `Authorization: Bearer <token>`: the scheme in any case
// (RFC 7235 section 2.1), the token without surrounding blanks; "" when the
// header is absent, of another scheme or has no token.
std::string BearerToken(const HttpRequest& request);

}  // namespace station::server::net
