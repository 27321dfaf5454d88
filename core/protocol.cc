// JSON codec for the WebSocket protocols, validating as the spec requires.
#include "core/protocol.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <set>

#include "core/json_doc.h"

namespace station::core {
namespace {

// Common checks of every incoming message: size, syntax, "type".
Result<JsonDoc> ParseMessage(std::string_view text, const ProtocolLimits& limits) {
  if (text.size() > limits.max_message_bytes) {
    return Fail("message of " + std::to_string(text.size()) + " bytes exceeds the limit of " +
                std::to_string(limits.max_message_bytes));
  }
  auto doc = ParseJsonDoc(text, "message", /*max_depth=*/8);
  if (!doc.ok()) return doc.error();
  if (!doc->root.is_object()) return Fail("message: expected a JSON object");
  auto type = doc->root.find("type");
  if (type == doc->root.end() || !type->is_string())
    return Fail("message: missing string field \"type\"");
  return doc;
}

// The optional C-arm angles of a `view` or `shot`: both or neither, in range.
std::optional<CarmAngles> OptionalCarmAngles(const FieldReader& r) {
  const bool orbital = r.Has(r.Root(), "orbital");
  const bool angular = r.Has(r.Root(), "angular");
  if (!orbital && !angular) return std::nullopt;
  if (orbital != angular)
    r.Fail(orbital ? "/angular" : "/orbital", "is needed with the other angle");
  const CarmAngles a{r.Number(r.Root(), "", "orbital"), r.Number(r.Root(), "", "angular")};
  if (!(std::abs(a.orbital_deg) <= 180)) r.Fail("/orbital", "must be in [-180, 180] degrees");
  if (!(std::abs(a.angular_deg) <= 90)) r.Fail("/angular", "must be in [-90, 90] degrees");
  return a;
}

std::string Name(const FieldReader& r, const Json& obj, const std::string& key,
                 const ProtocolLimits& limits) {
  std::string s = r.String(obj, "", key);
  if (s.empty() || s.size() > limits.max_name_chars) {
    r.Fail("/" + key, "must be 1 to " + std::to_string(limits.max_name_chars) + " characters");
  }
  for (unsigned char c : s) {
    if (c < 0x20) r.Fail("/" + key, "must not contain control characters");
  }
  return s;
}

// A top-level counter or clock reading (seq, t_us, server_us, agent_us):
// 0..kMaxProtocolInteger, so the server's arithmetic on them cannot overflow.
int64_t NonNegative(const FieldReader& r, const Json& j, const char* key) {
  const int64_t value = r.Integer(j, "", key);
  if (value < 0 || value > kMaxProtocolInteger) r.Fail(std::string("/") + key, "must be 0..2^53-1");
  return value;
}

// "width" and "height" of an image, 1..16384 px each.
void ReadImageSize(const FieldReader& r, const Json& j, int* width, int* height) {
  const int64_t w = r.Integer(j, "", "width"), h = r.Integer(j, "", "height");
  if (w <= 0 || w > 16384) r.Fail("/width", "must be 1..16384");
  if (h <= 0 || h > 16384) r.Fail("/height", "must be 1..16384");
  *width = static_cast<int>(w);
  *height = static_cast<int>(h);
}

HelloMessage DecodeHello(const FieldReader& r, const ProtocolLimits& limits) {
  const Json& j = r.Root();
  HelloMessage m;
  m.camera = Name(r, j, "camera", limits);
  ReadImageSize(r, j, &m.width, &m.height);
  m.fps = r.NumberOr(j, "", "fps", 0.0);
  if (m.fps < 0 || m.fps > 10000) r.Fail("/fps", "must be 0..10000");
  if (r.Has(j, "agent")) {
    m.agent = r.String(j, "", "agent");
    if (m.agent.size() > 128) r.Fail("/agent", "must be at most 128 characters");
  }
  if (r.Has(j, "timestamps")) {
    m.timestamp_source = r.String(j, "", "timestamps");
    if (m.timestamp_source != "sensor" && m.timestamp_source != "arrival")
      r.Fail("/timestamps", "must be \"sensor\" or \"arrival\"");
  }
  return m;
}

PreviewMessage DecodePreview(const FieldReader& r, const ProtocolLimits& limits) {
  const Json& j = r.Root();
  PreviewMessage m;
  m.camera = Name(r, j, "camera", limits);
  m.seq = NonNegative(r, j, "seq");
  ReadImageSize(r, j, &m.width, &m.height);
  m.jpeg_base64 = r.String(j, "", "jpeg_base64");
  // "/9j/" is the base64 of a JPEG's FF D8 FF start.
  if (m.jpeg_base64.rfind("/9j/", 0) != 0) r.Fail("/jpeg_base64", "must be a base64 JPEG");
  const bool base64 = std::all_of(m.jpeg_base64.begin(), m.jpeg_base64.end(), [](char c) {
    return std::isalnum(static_cast<unsigned char>(c)) || c == '+' || c == '/' || c == '=';
  });
  if (!base64 || m.jpeg_base64.size() % 4 != 0) r.Fail("/jpeg_base64", "must be base64");
  return m;
}

FrameMessage DecodeFrame(const FieldReader& r, const ProtocolLimits& limits) {
  const Json& j = r.Root();
  FrameMessage m;
  m.camera = Name(r, j, "camera", limits);
  m.seq = NonNegative(r, j, "seq");
  m.t_us = NonNegative(r, j, "t_us");
  const Json& markers = r.Array(j, "", "markers");
  if (markers.size() > limits.max_markers) {
    r.Fail("/markers", "at most " + std::to_string(limits.max_markers) + " markers per frame");
  }
  for (size_t i = 0; i < markers.size(); ++i) {
    const std::string ptr = "/markers/" + std::to_string(i);
    MarkerObservation o;
    const int64_t id = r.Integer(markers[i], ptr, "id");
    if (id < 1 || id > 255) r.Fail(ptr + "/id", "must be 1..255");
    o.id = static_cast<int>(id);
    o.u = r.Number(markers[i], ptr, "u");
    o.v = r.Number(markers[i], ptr, "v");
    o.area = r.NumberOr(markers[i], ptr, "area", 0.0);
    if (o.area < 0) r.Fail(ptr + "/area", "must be >= 0");
    if (r.Has(markers[i], "quality")) {
      o.quality = r.Number(markers[i], ptr, "quality");
      if (!(*o.quality >= 0 && *o.quality <= 1)) r.Fail(ptr + "/quality", "must be 0..1");
    }
    m.markers.push_back(o);
  }
  return m;
}

template <typename T, typename F>
Result<T> DecodeTyped(const JsonDoc& doc, std::string_view type, F&& f) {
  auto r = DecodeJson<T>(doc, std::forward<F>(f));
  if (!r.ok()) {
    // "message: markers[0].u: expected a number" -> "frame: markers[0].u: ..."
    // "message:1: markers[0].u: ..." -> "frame: markers[0].u: ...": one-line
    // messages need no line number.
    std::string msg = r.error().message;
    if (msg.rfind("message:", 0) == 0) {
      const size_t rest = msg.find(": ");
      msg = std::string(type) + (rest == std::string::npos ? msg.substr(7) : msg.substr(rest));
    }
    return Fail(msg);
  }
  return r;
}

}  // namespace

Result<AgentMessage> ParseAgentMessage(std::string_view text, const ProtocolLimits& limits) {
  auto doc = ParseMessage(text, limits);
  if (!doc.ok()) return doc.error();
  const std::string type = doc->root["type"].get<std::string>();
  if (type == "hello") {
    auto m = DecodeTyped<HelloMessage>(
        *doc, type, [&](const FieldReader& r) { return DecodeHello(r, limits); });
    if (!m.ok()) return m.error();
    return AgentMessage(*m);
  }
  if (type == "frame") {
    auto m = DecodeTyped<FrameMessage>(
        *doc, type, [&](const FieldReader& r) { return DecodeFrame(r, limits); });
    if (!m.ok()) return m.error();
    return AgentMessage(*m);
  }
  if (type == "pong") {
    auto m = DecodeTyped<PongMessage>(*doc, type, [](const FieldReader& r) {
      return PongMessage{NonNegative(r, r.Root(), "server_us"),
                         NonNegative(r, r.Root(), "agent_us")};
    });
    if (!m.ok()) return m.error();
    return AgentMessage(*m);
  }
  if (type == "preview") {
    auto m = DecodeTyped<PreviewMessage>(
        *doc, type, [&](const FieldReader& r) { return DecodePreview(r, limits); });
    if (!m.ok()) return m.error();
    return AgentMessage(*m);
  }
  return Fail("message: unknown type \"" + type.substr(0, 32) + "\"");
}

Result<ServerToAgentMessage> ParseServerToAgentMessage(std::string_view text,
                                                       const ProtocolLimits& limits) {
  ProtocolLimits server_limits = limits;
  server_limits.max_message_bytes = std::max<size_t>(limits.max_message_bytes, 1 << 20);
  auto doc = ParseMessage(text, server_limits);
  if (!doc.ok()) return doc.error();
  const std::string type = doc->root["type"].get<std::string>();
  if (type == "ping") {
    auto m = DecodeTyped<PingMessage>(*doc, type, [](const FieldReader& r) {
      return PingMessage{NonNegative(r, r.Root(), "server_us")};
    });
    if (!m.ok()) return m.error();
    return ServerToAgentMessage(*m);
  }
  if (type == "config") return ServerToAgentMessage(ConfigMessage{doc->root});
  if (type == "still") {
    auto m = DecodeTyped<StillRequestMessage>(*doc, type, [&](const FieldReader& r) {
      StillRequestMessage still{Name(r, r.Root(), "capture", limits),
                                r.String(r.Root(), "", "upload")};
      if (still.upload.rfind("/api/", 0) != 0 || still.upload.size() > 256)
        r.Fail("/upload", "must be a server path starting /api/");
      return still;
    });
    if (!m.ok()) return m.error();
    return ServerToAgentMessage(*m);
  }
  if (type == "error") {
    auto m = DecodeTyped<ErrorMessage>(*doc, type, [](const FieldReader& r) {
      return ErrorMessage{r.String(r.Root(), "", "message")};
    });
    if (!m.ok()) return m.error();
    return ServerToAgentMessage(*m);
  }
  return Fail("message: unknown type \"" + type.substr(0, 32) + "\"");
}

Result<BrowserMessage> ParseBrowserMessage(std::string_view text, const ProtocolLimits& limits) {
  auto doc = ParseMessage(text, limits);
  if (!doc.ok()) return doc.error();
  const std::string type = doc->root["type"].get<std::string>();
  if (type == "view") {
    auto m = DecodeTyped<ViewMessage>(*doc, type, [&](const FieldReader& r) {
      return ViewMessage{Name(r, r.Root(), "id", limits), OptionalCarmAngles(r)};
    });
    if (!m.ok()) return m.error();
    return BrowserMessage(*m);
  }
  if (type == "shot") {
    auto m = DecodeTyped<ShotMessage>(*doc, type, [&](const FieldReader& r) {
      return ShotMessage{Name(r, r.Root(), "view", limits), OptionalCarmAngles(r)};
    });
    if (!m.ok()) return m.error();
    return BrowserMessage(*m);
  }
  return Fail("message: unknown type \"" + type.substr(0, 32) + "\"");
}

Result<LiveAuthMessage> ParseLiveAuthMessage(std::string_view text, const ProtocolLimits& limits) {
  auto doc = ParseMessage(text, limits);
  if (!doc.ok()) return doc.error();
  if (doc->root["type"] != "auth") return Fail("message: expected type \"auth\"");
  return DecodeTyped<LiveAuthMessage>(*doc, "auth", [](const FieldReader& r) {
    LiveAuthMessage m{r.String(r.Root(), "", "token")};
    const bool printable =
        std::all_of(m.token.begin(), m.token.end(), [](char c) { return c > 0x20 && c < 0x7F; });
    if (m.token.empty() || m.token.size() > 256 || !printable)
      r.Fail("/token", "must be 1 to 256 printable characters");
    return m;
  });
}

Result<PoseMessage> ParsePoseMessage(std::string_view text) {
  ProtocolLimits limits;
  limits.max_message_bytes = 1 << 20;
  auto doc = ParseMessage(text, limits);
  if (!doc.ok()) return doc.error();
  if (doc->root["type"] != "pose") return Fail("message: expected type \"pose\"");
  return DecodeTyped<PoseMessage>(*doc, "pose", [](const FieldReader& r) {
    const Json& j = r.Root();
    PoseMessage m;
    m.t_us = r.Integer(j, "", "t_us");
    m.tool = r.String(j, "", "tool");
    const Json& vis = j.contains("visible") ? j["visible"] : Json();
    if (!vis.is_boolean()) r.Fail("/visible", "expected true or false");
    m.visible = vis.get<bool>();
    if (m.visible) {
      m.tip = r.Vector3(j, "", "tip");
      const Eigen::MatrixXd q = r.Matrix(j, "", "rotation", 1, 4);
      m.rotation = Eigen::Quaterniond(q(0, 0), q(0, 1), q(0, 2), q(0, 3));
      m.rms_mm = r.NumberOr(j, "", "rms_mm", 0.0);
    }
    if (r.Has(j, "cameras")) {
      for (const auto& c : r.Array(j, "", "cameras")) {
        if (c.is_string()) m.cameras.push_back(c.get<std::string>());
      }
    }
    if (r.Has(j, "latency_us")) m.latency_us = r.Integer(j, "", "latency_us");
    if (r.Has(j, "reason")) m.reason = r.String(j, "", "reason");
    if (r.Has(j, "markers_seen")) {
      for (const auto& [camera, n] : r.Object(j, "", "markers_seen").items())
        if (n.is_number_integer()) m.markers_seen[camera] = n.get<int>();
    }
    return m;
  });
}

Status ValidateFrameForImage(const FrameMessage& frame, int width, int height) {
  for (size_t i = 0; i < frame.markers.size(); ++i) {
    const auto& m = frame.markers[i];
    if (m.u < -0.5 || m.v < -0.5 || m.u > width - 0.5 || m.v > height - 0.5) {
      return Fail("frame: markers[" + std::to_string(i) + "]: pixel (" + std::to_string(m.u) +
                  ", " + std::to_string(m.v) + ") lies outside the " + std::to_string(width) + "x" +
                  std::to_string(height) + " image of camera '" + frame.camera + "'");
    }
  }
  return OkStatus();
}

Status CheckCaptureTime(const FrameMessage& frame, int64_t server_now_us,
                        const CaptureTimeBounds& bounds) {
  // Both sides are within 0..2^53, so the difference cannot overflow.
  const int64_t ahead_us = frame.t_us - server_now_us;
  if (ahead_us <= bounds.max_ahead_us && -ahead_us <= bounds.max_behind_us) return OkStatus();
  char text[160];
  std::snprintf(text, sizeof text, "frame: t_us lies %.3f s %s the server's clock",
                static_cast<double>(std::abs(ahead_us)) * 1e-6,
                ahead_us > 0 ? "ahead of" : "behind");
  return Fail(std::string(text) + " (camera '" + frame.camera +
              "'): is the agent's clock synchronised (ping/pong)?");
}

std::string Encode(const HelloMessage& m) {
  Json j{{"type", "hello"},    {"camera", m.camera}, {"width", m.width},
         {"height", m.height}, {"fps", m.fps},       {"agent", m.agent}};
  if (!m.timestamp_source.empty()) j["timestamps"] = m.timestamp_source;
  return j.dump();
}

std::string Encode(const FrameMessage& m) {
  Json markers = Json::array();
  for (const auto& o : m.markers) {
    // Centroids to 1/1000 px: sub-pixel precision without float noise.
    Json marker{{"id", o.id},
                {"u", std::round(o.u * 1000.0) / 1000.0},
                {"v", std::round(o.v * 1000.0) / 1000.0},
                {"area", std::round(o.area * 10.0) / 10.0}};
    if (o.quality) marker["quality"] = std::round(*o.quality * 1000.0) / 1000.0;
    markers.push_back(std::move(marker));
  }
  return Json{{"type", "frame"},
              {"camera", m.camera},
              {"seq", m.seq},
              {"t_us", m.t_us},
              {"markers", markers}}
      .dump();
}

std::string Encode(const PongMessage& m) {
  return Json{{"type", "pong"}, {"server_us", m.server_us}, {"agent_us", m.agent_us}}.dump();
}
std::string Encode(const PreviewMessage& m) {
  return Json{{"type", "preview"}, {"camera", m.camera}, {"seq", m.seq},
              {"width", m.width},  {"height", m.height}, {"jpeg_base64", m.jpeg_base64}}
      .dump();
}
std::string Encode(const PingMessage& m) {
  return Json{{"type", "ping"}, {"server_us", m.server_us}}.dump();
}
std::string Encode(const ConfigMessage& m) {
  Json j = m.body.is_object() ? m.body : Json::object();
  j["type"] = "config";
  return j.dump();
}
std::string Encode(const ErrorMessage& m) {
  return Json{{"type", "error"}, {"message", m.message}}.dump();
}
std::string Encode(const StillRequestMessage& m) {
  return Json{{"type", "still"}, {"capture", m.capture}, {"upload", m.upload}}.dump();
}

std::string Encode(const PoseMessage& m) {
  Json j{{"type", "pose"}, {"t_us", m.t_us}, {"tool", m.tool}, {"visible", m.visible}};
  if (m.visible) {
    j["tip"] = ToJson(m.tip);
    const Eigen::Quaterniond q =
        m.rotation.w() < 0 ? Eigen::Quaterniond(-m.rotation.coeffs()) : m.rotation;
    j["rotation"] = Json::array({q.w(), q.x(), q.y(), q.z()});
    Json markers = Json::array();
    for (const auto& p : m.markers) markers.push_back(ToJson(p));
    j["markers"] = markers;
    j["marker_ids"] = m.marker_ids;
    j["rms_mm"] = m.rms_mm;
  }
  j["cameras"] = m.cameras;
  j["latency_us"] = m.latency_us;
  if (!m.visible) {
    j["reason"] = m.reason;
    j["markers_seen"] = m.markers_seen;
  }
  return j.dump();
}

std::string Encode(const CamerasMessage& m) {
  Json cams = Json::array();
  for (const auto& c : m.cameras) cams.push_back(CameraStatusToJson(c));
  return Json{{"type", "cameras"}, {"cameras", cams}}.dump();
}

namespace {
Json WithAngles(Json j, const std::optional<CarmAngles>& angles) {
  if (angles) {
    j["orbital"] = angles->orbital_deg;
    j["angular"] = angles->angular_deg;
  }
  return j;
}
}  // namespace

std::string Encode(const ViewMessage& m) {
  return WithAngles({{"type", "view"}, {"id", m.id}}, m.angles).dump();
}
std::string Encode(const ShotMessage& m) {
  return WithAngles({{"type", "shot"}, {"view", m.view}}, m.angles).dump();
}

// ---- session and registration events, camera status ----

namespace {

// A server -> browser message of type `type`: as big as the server sends.
Result<JsonDoc> ParseLiveEvent(std::string_view text, std::string_view type) {
  ProtocolLimits limits;
  limits.max_message_bytes = 1 << 20;
  auto doc = ParseMessage(text, limits);
  if (!doc.ok()) return doc.error();
  if (doc->root["type"] != type)
    return Fail("message: expected type \"" + std::string(type) + "\"");
  return doc;
}

}  // namespace

Result<SessionEventMessage> ParseSessionEvent(std::string_view text) {
  auto doc = ParseLiveEvent(text, "session");
  if (!doc.ok()) return doc.error();
  return DecodeTyped<SessionEventMessage>(*doc, "session", [](const FieldReader& r) {
    const Json& j = r.Root();
    SessionEventMessage m;
    m.event = r.String(j, "", "event");
    if (m.event != "started" && m.event != "stopped") {
      r.Fail("/event", "must be \"started\" or \"stopped\"");
    }
    if (r.Integer(j, "", "id") <= 0) r.Fail("/id", "must be >= 1");
    m.session = j;
    m.session.erase("type");
    m.session.erase("event");
    return m;
  });
}

Result<RegistrationEventMessage> ParseRegistrationEvent(std::string_view text) {
  auto doc = ParseLiveEvent(text, "registration");
  if (!doc.ok()) return doc.error();
  return DecodeTyped<RegistrationEventMessage>(*doc, "registration", [](const FieldReader& r) {
    const Json& j = r.Root();
    RegistrationEventMessage m;
    m.source = r.String(j, "", "source");
    if (m.source != "default" && m.source != "file" && m.source != "solved") {
      r.Fail("/source", "must be \"default\", \"file\" or \"solved\"");
    }
    m.fre_mm = r.Number(j, "", "fre_mm");
    if (m.fre_mm < 0) r.Fail("/fre_mm", "must be >= 0");
    return m;
  });
}

std::string Encode(const SessionEventMessage& m) {
  Json j = m.session.is_object() ? m.session : Json::object();
  j["type"] = "session";
  j["event"] = m.event;
  // Trainee and task are users' text: replace bad UTF-8 rather than throw.
  return j.dump(-1, ' ', false, Json::error_handler_t::replace);
}

std::string EncodeRedacted(const SessionEventMessage& m) {
  Json j{{"type", "session"}, {"event", m.event}};
  // Target views are the task, not personal: the trainee's screen shows them.
  for (const char* key : {"id", "state", "mode", "target_views"}) {
    if (m.session.is_object() && m.session.contains(key)) j[key] = m.session[key];
  }
  return j.dump();
}

std::string Encode(const RegistrationEventMessage& m) {
  return Json{{"type", "registration"}, {"source", m.source}, {"fre_mm", m.fre_mm}}.dump();
}

Json CameraStatusToJson(const CameraStatus& c) {
  Json j{{"name", c.name},
         {"connected", c.connected},
         {"fps", c.fps},
         {"frames", c.frames},
         {"dropped_frames", c.dropped_frames},
         {"clock_offset_us", c.clock_offset_us},
         {"markers_seen", c.markers_seen},
         {"last_frame_age_ms", c.last_frame_age_ms},
         {"calibrated", c.calibrated}};
  // "sensor" or "arrival"; null when the agent did not say.
  j["timestamps"] = c.timestamp_source.empty() ? Json(nullptr) : Json(c.timestamp_source);
  j["timestamp_source"] = j["timestamps"];  // the name GET /api/cameras documents (issue 14)
  return j;
}

}  // namespace station::core
