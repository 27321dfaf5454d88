// REST routing table and the HTTP value helpers.
#include "server/net/router.h"

#include <spdlog/spdlog.h>

#include <cctype>

#include "core/check.h"

namespace station::server::net {
namespace {

std::vector<std::string> Split(const std::string& path) {
  std::vector<std::string> out;
  size_t i = 1;
  while (i <= path.size()) {
    const size_t j = path.find('/', i);
    const size_t end = j == std::string::npos ? path.size() : j;
    out.push_back(path.substr(i, end - i));
    i = end + 1;
  }
  return out;
}

int HexValue(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

}  // namespace

std::string HttpRequest::Header(std::string_view name) const {
  auto it = headers.find(std::string(name));
  return it == headers.end() ? std::string() : it->second;
}

int StatusFor(core::ErrorCode code) {
  switch (code) {
    case core::ErrorCode::kInvalidArgument:
      return 400;
    case core::ErrorCode::kUnauthenticated:
      return 401;
    case core::ErrorCode::kNotFound:
      return 404;
    case core::ErrorCode::kConflict:
      return 409;
    case core::ErrorCode::kUnavailable:
      return 503;
    case core::ErrorCode::kInternal:
      break;
  }
  return 500;
}

HttpResponse ErrorResponse(const core::Error& error) {
  HttpResponse r = ErrorResponse(StatusFor(error.code), error.message);
  if (error.code == core::ErrorCode::kUnauthenticated) {
    r.headers.emplace_back("WWW-Authenticate", "Bearer");
  }
  return r;
}

HttpResponse ErrorResponse(int status, std::string_view message) {
  HttpResponse r;
  r.status = status;
  r.body = nlohmann::json{{"error", message}}.dump(-1, ' ', false,
                                                   nlohmann::json::error_handler_t::replace);
  return r;
}

HttpResponse BusyResponse(std::string_view message) {
  HttpResponse response = ErrorResponse(429, message);
  response.headers.emplace_back("Retry-After", "1");
  return response;
}

HttpResponse JsonResponse(const nlohmann::json& body, int status) {
  HttpResponse r;
  r.status = status;
  r.body = body.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
  return r;
}

std::string PercentDecode(std::string_view in, bool* ok, bool plus_is_space) {
  std::string out;
  out.reserve(in.size());
  *ok = true;
  for (size_t i = 0; i < in.size(); ++i) {
    const char c = in[i];
    if (c == '%') {
      const int hi = i + 1 < in.size() ? HexValue(in[i + 1]) : -1;
      const int lo = i + 2 < in.size() ? HexValue(in[i + 2]) : -1;
      if (hi < 0 || lo < 0) {
        *ok = false;
        return {};
      }
      out.push_back(static_cast<char>(hi * 16 + lo));
      i += 2;
    } else if (c == '+' && plus_is_space) {
      out.push_back(' ');
    } else {
      out.push_back(c);
    }
  }
  if (out.find('\0') != std::string::npos) *ok = false;
  return out;
}

std::string BearerToken(const HttpRequest& request) {
  const std::string value = request.Header("authorization");
  constexpr std::string_view kScheme = "bearer ";
  if (value.size() < kScheme.size()) return {};
  for (size_t i = 0; i < kScheme.size(); ++i) {
    if (std::tolower(static_cast<unsigned char>(value[i])) != kScheme[i]) return {};
  }
  constexpr const char* kBlanks = " \t";
  const size_t start = value.find_first_not_of(kBlanks, kScheme.size());
  if (start == std::string::npos) return {};
  const size_t end = value.find_last_not_of(kBlanks);
  return value.substr(start, end - start + 1);
}

bool ParseTarget(std::string_view target, std::string* path,
                 std::map<std::string, std::string>* query) {
  if (target.empty() || target.front() != '/') return false;
  const size_t q = target.find('?');
  bool ok = true;
  *path = PercentDecode(target.substr(0, q), &ok, false);
  if (!ok) return false;
  query->clear();
  if (q == std::string_view::npos) return true;
  std::string_view rest = target.substr(q + 1);
  while (!rest.empty()) {
    const size_t amp = rest.find('&');
    const std::string_view pair = rest.substr(0, amp);
    const size_t eq = pair.find('=');
    const std::string key = PercentDecode(pair.substr(0, eq), &ok, true);
    if (!ok) return false;
    const std::string value = eq == std::string_view::npos
                                  ? std::string()
                                  : PercentDecode(pair.substr(eq + 1), &ok, true);
    if (!ok) return false;
    if (!key.empty()) (*query)[key] = value;
    if (amp == std::string_view::npos) break;
    rest = rest.substr(amp + 1);
  }
  return true;
}

void Router::Add(std::string method, std::string pattern, RouteHandler handler,
                 RouteOptions options) {
  STATION_CHECK(!pattern.empty() && pattern.front() == '/', "route pattern must start with '/'");
  Route r{std::move(method), Split(pattern), std::move(handler), options};
  for (const auto& existing : routes_) {
    STATION_CHECK(!(existing.method == r.method && existing.segments == r.segments),
                  "route " + r.method + " " + pattern + " added twice");
  }
  routes_.push_back(std::move(r));
}

Router::Match Router::Find(const std::string& method, const std::string& path) const {
  Match match;
  if (path.empty() || path.front() != '/') return match;
  const std::vector<std::string> segments = Split(path);
  for (const auto& r : routes_) {
    if (r.segments.size() != segments.size()) continue;
    std::map<std::string, std::string> params;
    bool ok = true;
    for (size_t i = 0; i < segments.size() && ok; ++i) {
      const std::string& s = r.segments[i];
      if (s.size() > 2 && s.front() == '{' && s.back() == '}') {
        if (segments[i].empty())
          ok = false;
        else
          params[s.substr(1, s.size() - 2)] = segments[i];
      } else {
        ok = s == segments[i];
      }
    }
    if (!ok) continue;
    match.path_known = true;
    // HEAD is served by the GET handler (the session drops the body).
    if (r.method == method || (method == "HEAD" && r.method == "GET")) {
      match.handler = &r.handler;
      match.options = r.options;
      match.params = std::move(params);
      return match;
    }
  }
  return match;
}

HttpResponse Router::Run(const RouteHandler& handler, const HttpRequest& request) {
  // The request boundary: a throwing handler is a bug, answered with 500 and
  // logged once here.
  try {
    return handler(request);
  } catch (const std::exception& e) {
    spdlog::error("http: {} {} failed: {}", request.method, request.path, e.what());
    return ErrorResponse(core::Internal("internal error"));
  }
}

std::optional<HttpResponse> Router::Handle(HttpRequest request) const {
  Match m = Find(request.method, request.path);
  if (!m.path_known) return std::nullopt;
  // 405 is about HTTP itself, not a kind of service error: stated here.
  if (!m.handler)
    return ErrorResponse(405, "method " + request.method + " not allowed on " + request.path);
  request.params = std::move(m.params);
  return Run(*m.handler, request);
}

}  // namespace station::server::net
