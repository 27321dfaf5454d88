#include "server/sessions/request_body.h"

#include <charconv>

namespace station::server::sessions {

using server::net::ErrorResponse;
using server::net::HttpRequest;
using server::net::HttpResponse;

namespace {
constexpr size_t kMaxJsonBody = 64 * 1024;
}  // namespace

std::variant<nlohmann::json, HttpResponse> JsonBody(const HttpRequest& request) {
  // 413 is about the HTTP message, not a kind of service error: stated here.
  if (request.body.size() > kMaxJsonBody) return ErrorResponse(413, "request body too large");
  auto body = nlohmann::json::parse(request.body, nullptr, /*allow_exceptions=*/false);
  if (body.is_discarded()) return ErrorResponse(core::Fail("request body is not valid JSON"));
  if (!body.is_object()) return ErrorResponse(core::Fail("request body must be a JSON object"));
  return body;
}

std::optional<std::string> StringField(const nlohmann::json& body, const char* name, bool required,
                                       HttpResponse* error) {
  auto it = body.find(name);
  if (it == body.end()) {
    if (required) *error = ErrorResponse(core::Fail(std::string("missing field \"") + name + "\""));
    return std::nullopt;
  }
  if (!it->is_string()) {
    *error = ErrorResponse(core::Fail(std::string("field \"") + name + "\" must be a string"));
    return std::nullopt;
  }
  return it->get<std::string>();
}

std::optional<int64_t> ParseId(const std::string& text) {
  if (text.empty() || text.size() > 18 || text.front() == '0') return std::nullopt;
  int64_t id = 0;
  const auto r = std::from_chars(text.data(), text.data() + text.size(), id);
  if (r.ec != std::errc() || r.ptr != text.data() + text.size() || id <= 0) return std::nullopt;
  return id;
}

std::variant<int64_t, HttpResponse> IdParam(const HttpRequest& request, const char* what) {
  auto it = request.params.find("id");
  auto id = it == request.params.end() ? std::nullopt : ParseId(it->second);
  if (!id) {
    return ErrorResponse(core::Fail(std::string("bad ") + what + " id \"" +
                                    (it == request.params.end() ? std::string() : it->second) +
                                    "\": expected a positive integer"));
  }
  return *id;
}

}  // namespace station::server::sessions
