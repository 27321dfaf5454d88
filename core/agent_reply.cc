// Codec of the agents' config reports and config errors.
#include "core/agent_reply.h"

#include "core/json_doc.h"

namespace station::core {
namespace {

// A short printable string field ("camera", "request"); empty when absent
// and not `required`.
std::string ShortString(const FieldReader& r, const Json& j, const std::string& key,
                        size_t max_chars, bool required) {
  if (!required && !r.Has(j, key)) return {};
  std::string s = r.String(j, "", key);
  if ((required && s.empty()) || s.size() > max_chars) {
    r.Fail("/" + key, "must be " + std::string(required ? "1" : "0") + " to " +
                          std::to_string(max_chars) + " characters");
  }
  for (unsigned char c : s) {
    if (c < 0x20) r.Fail("/" + key, "must not contain control characters");
  }
  return s;
}

AgentReply DecodeConfig(const FieldReader& r, const ProtocolLimits& limits) {
  const Json& j = r.Root();
  AgentConfigMessage m;
  m.camera = ShortString(r, j, "camera", limits.max_name_chars, true);
  m.request = ShortString(r, j, "request", 64, false);
  if (r.Has(j, "persisted")) {
    if (!j.at("persisted").is_boolean()) r.Fail("/persisted", "expected true or false");
    m.persisted = j.at("persisted").get<bool>();
  }
  m.config = r.Object(j, "", "config");
  r.Array(m.config, "/config", "markers");
  return m;
}

AgentReply DecodeError(const FieldReader& r) {
  return AgentErrorMessage{r.String(r.Root(), "", "message"),
                           ShortString(r, r.Root(), "request", 64, false)};
}

}  // namespace

std::optional<Result<AgentReply>> ParseAgentReply(std::string_view text,
                                                  const ProtocolLimits& limits) {
  if (text.size() > limits.max_message_bytes) return std::nullopt;
  auto doc = ParseJsonDoc(text, "message", /*max_depth=*/8);
  if (!doc.ok() || !doc->root.is_object()) return std::nullopt;
  auto type = doc->root.find("type");
  if (type == doc->root.end() || !type->is_string()) return std::nullopt;
  const std::string t = type->get<std::string>();
  if (t != "config" && t != "error") return std::nullopt;
  auto m = DecodeJson<AgentReply>(*doc, [&](const FieldReader& r) {
    return t == "config" ? DecodeConfig(r, limits) : DecodeError(r);
  });
  if (m.ok()) return m;
  // "message:1: config.markers: missing" -> "config: config.markers: missing".
  std::string message = m.error().message;
  const size_t rest = message.find(": ");
  return Result<AgentReply>(
      Fail(t + (rest == std::string::npos ? ": " + message : message.substr(rest))));
}

std::string Encode(const AgentConfigMessage& m) {
  Json j{
      {"type", "config"}, {"camera", m.camera}, {"persisted", m.persisted}, {"config", m.config}};
  if (!m.request.empty()) j["request"] = m.request;
  return j.dump();
}

std::string Encode(const AgentErrorMessage& m) {
  Json j{{"type", "error"}, {"message", m.message}};
  if (!m.request.empty()) j["request"] = m.request;
  return j.dump(-1, ' ', false, Json::error_handler_t::replace);
}

}  // namespace station::core
