// For route tests: a request sent through a Router as a socket would send it
// (target parsed, bearer token and content type as headers, a documentation
// address as the peer), without a server.
#pragma once

#include <string>

#include "core/check.h"
#include "server/net/router.h"

namespace station::server::net::testing {

inline HttpResponse CallRoute(Router& router, const std::string& method, const std::string& target,
                              const std::string& body, const std::string& token,
                              const std::string& content_type = "application/json") {
  HttpRequest r;
  r.method = method;
  r.target = target;
  STATION_CHECK(ParseTarget(target, &r.path, &r.query), "target");
  r.body = body;
  r.remote_address = "192.0.2.1";  // RFC 5737 documentation address
  r.headers["content-type"] = content_type;
  if (!token.empty()) r.headers["authorization"] = "Bearer " + token;
  auto response = router.Handle(r);
  STATION_CHECK(response.has_value(), "no route for " + target);
  return *response;
}

}  // namespace station::server::net::testing
