// Fuzzes what the HTTP session does with a request target before any
// handler runs: ParseTarget (path and query, percent decoding) and the route
// lookup, over a table shaped like the server's. The input is
// "METHOD TARGET" (the request line without the version).
#include <cstddef>
#include <cstdint>
#include <map>
#include <string>

#include "fuzz/fuzz_check.h"
#include "server/net/router.h"

namespace {

using station::server::net::HttpRequest;
using station::server::net::HttpResponse;
using station::server::net::Router;

const Router& Routes() {
  static const Router* router = [] {
    auto* r = new Router;
    const auto ok = [](const HttpRequest&) { return HttpResponse{}; };
    for (const char* pattern :
         {"/api/sessions", "/api/sessions/{id}", "/api/sessions/{id}/start",
          "/api/sessions/{id}/stop", "/api/sessions/{id}/path", "/api/trainees/{id}",
          "/api/captures/{id}/stills/{camera}", "/api/calibration/jobs/{job}/accept",
          "/api/views/render.jpg", "/api/views/{name}/{file}", "/metrics"}) {
      r->Add("GET", pattern, ok);
      r->Add("POST", pattern, ok);
    }
    r->Add("DELETE", "/api/trainees/{id}", ok);
    return r;
  }();
  return *router;
}

void CheckDecoded(const std::string& path, const std::map<std::string, std::string>& query) {
  FUZZ_CHECK(!path.empty() && path.front() == '/', "decoded path does not start with '/'");
  FUZZ_CHECK(path.find('\0') == std::string::npos, "NUL in decoded path");
  for (const auto& [key, value] : query) {
    FUZZ_CHECK(!key.empty(), "empty query key");
    FUZZ_CHECK(key.find('\0') == std::string::npos && value.find('\0') == std::string::npos,
               "NUL in decoded query");
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view text = station::fuzz::AsText(data, size);
  const size_t space = text.find(' ');
  if (space == std::string_view::npos) return 0;
  const std::string method(text.substr(0, space));
  const std::string_view target = text.substr(space + 1);

  bool ok = false;
  (void)station::server::net::PercentDecode(target, &ok, true);
  std::string path;
  std::map<std::string, std::string> query;
  if (!station::server::net::ParseTarget(target, &path, &query)) return 0;
  CheckDecoded(path, query);

  const Router::Match match = Routes().Find(method, path);
  FUZZ_CHECK(match.path_known || !match.handler, "a handler for an unknown path");
  for (const auto& [name, value] : match.params) {
    FUZZ_CHECK(!value.empty(), "empty route parameter " + name);
    FUZZ_CHECK(value.find('/') == std::string::npos, "'/' in route parameter " + name);
  }
  HttpRequest request;
  request.method = method;
  request.target = std::string(target);
  request.path = path;
  request.query = query;
  const auto response = Routes().Handle(request);
  FUZZ_CHECK(response.has_value() == match.path_known, "Handle and Find disagree on " + path);
  return 0;
}
