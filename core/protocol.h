// Messages of the agent and browser WebSocket protocols (spec sections 1-2)
// and their JSON codec. Every decoder treats its input as untrusted.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

#include "core/result.h"

namespace station::core {

struct ProtocolLimits {
  size_t max_message_bytes = 64 * 1024;  // spec: larger messages are rejected
  size_t max_markers = 64;
  size_t max_name_chars = 64;
};

// ---- agent -> server ----
struct MarkerObservation {
  int id = 0;
  double u = 0, v = 0;  // raw (distorted) pixel centroid
  double area = 0;      // pixels
  // Extension: how marker-like the blob is (0..1, shading and shape), so the
  // server can prefer the consistent blob when two share an id.
  std::optional<double> quality;
};

struct HelloMessage {
  std::string camera;
  int width = 0;
  int height = 0;
  double fps = 0;
  std::string agent;
  // Extension `"timestamps"`: where t_us comes from: "sensor" (the camera's
  // own capture timestamp) or "arrival" (when the frame reached the agent);
  // empty when the agent does not say.
  std::string timestamp_source;
};

// Spec section 6: several markers may share an id (several tools, or a
// calibration frame of same-coloured markers).
struct FrameMessage {
  std::string camera;
  int64_t seq = 0;
  int64_t t_us = 0;  // capture instant on the server's clock
  std::vector<MarkerObservation> markers;
};

struct PongMessage {
  int64_t server_us = 0;
  int64_t agent_us = 0;
};

// Extension: a low-rate JPEG of what the camera sees (detections drawn), for
// aiming cameras from the dashboard; only with the agent's --preview-every.
struct PreviewMessage {
  std::string camera;
  int64_t seq = 0;
  int width = 0;
  int height = 0;
  std::string jpeg_base64;  // standard base64 of a JPEG file
};

using AgentMessage = std::variant<HelloMessage, FrameMessage, PongMessage, PreviewMessage>;

// ---- server -> agent ----
struct PingMessage {
  int64_t server_us = 0;
};
// Free-form settings (e.g. HSV thresholds); `body` holds the whole message.
struct ConfigMessage {
  nlohmann::json body = nlohmann::json::object();
};
struct ErrorMessage {
  std::string message;
};

// Extension: asks the agent for one full-resolution still (chessboard
// intrinsics); the agent POSTs it, with its agent token, to `upload` (a path
// on the server) as image/png.
struct StillRequestMessage {
  std::string capture;  // the capture it belongs to
  std::string upload;   // e.g. /api/captures/ID/stills/left
};

using ServerToAgentMessage =
    std::variant<PingMessage, ConfigMessage, ErrorMessage, StillRequestMessage>;

// ---- server -> browser ----
struct PoseMessage {
  int64_t t_us = 0;
  std::string tool = "probe";
  bool visible = false;
  Eigen::Vector3d tip = Eigen::Vector3d::Zero();
  Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();  // world_from_tool
  std::vector<Eigen::Vector3d> markers;  // triangulated markers used, world mm
  std::vector<int> marker_ids;           // ids of `markers` (extension)
  double rms_mm = 0;
  std::vector<std::string> cameras;
  int64_t latency_us = 0;
  // Spec section 6, for visible:false: which gate refused the pose (a short
  // phrase) and how many tool markers each camera saw.
  std::string reason;
  std::map<std::string, int> markers_seen;
};

struct CameraStatus {
  std::string name;
  bool connected = false;
  double fps = 0;
  int64_t frames = 0;
  int64_t dropped_frames = 0;
  int64_t clock_offset_us = 0;
  int markers_seen = 0;
  int64_t last_frame_age_ms = -1;  // -1: never
  // Extensions: whether the calibration in force has the camera (set-up
  // captures record an uncalibrated one, tracking ignores it), and where its
  // agent takes capture times from (HelloMessage::timestamp_source).
  bool calibrated = true;
  std::string timestamp_source;
};

struct CamerasMessage {
  std::vector<CameraStatus> cameras;
};

// ---- browser -> server ----
// Extension: where the C-arm is (DICOM: orbital LAO positive within
// [-180, 180], angular cranial positive within [-90, 90]). A trainee moves
// the C-arm off the presets, so `view` and `shot` may carry
// "orbital"/"angular" (both or neither); the id is then "custom".
struct CarmAngles {
  double orbital_deg = 0;
  double angular_deg = 0;
};
struct ViewMessage {
  std::string id;
  std::optional<CarmAngles> angles;
};
struct ShotMessage {
  std::string view;
  std::optional<CarmAngles> angles;
};
using BrowserMessage = std::variant<ViewMessage, ShotMessage>;
// Extension: `{"type":"auth","token":"..."}` from an instructor's page on
// /ws/live; with a valid token its session events come in full.
struct LiveAuthMessage {
  std::string token;
};

// Decoders: errors are one line naming the field and what is wrong
// ("frame: markers[2].area: must be >= 0"). Pixel-range checks need the
// camera's image size: see ValidateFrameForImage.
Result<AgentMessage> ParseAgentMessage(std::string_view text, const ProtocolLimits& limits = {});
Result<ServerToAgentMessage> ParseServerToAgentMessage(std::string_view text,
                                                       const ProtocolLimits& limits = {});
Result<BrowserMessage> ParseBrowserMessage(std::string_view text,
                                           const ProtocolLimits& limits = {});
Result<PoseMessage> ParsePoseMessage(std::string_view text);
// An `auth` message (1 to 256 printable characters of token).
Result<LiveAuthMessage> ParseLiveAuthMessage(std::string_view text,
                                             const ProtocolLimits& limits = {});

// Every marker centroid must lie inside the width x height image.
Status ValidateFrameForImage(const FrameMessage& frame, int width, int height);

// The largest `seq`, `t_us`, `server_us` and `agent_us` the decoders take:
// 2^53 - 1, the integers a JSON number holds exactly (about 285 years of
// microseconds), so differences and sums of two of them never overflow.
inline constexpr int64_t kMaxProtocolInteger = (int64_t{1} << 53) - 1;

// How far a frame's capture time may lie from the server's clock when it
// arrives. Ahead: only a wrong clock stamps the future (agents correct theirs
// to a few ms); behind: older frames are of no use to live tracking.
struct CaptureTimeBounds {
  int64_t max_ahead_us = 1'000'000;
  int64_t max_behind_us = 10'000'000;
};
// Error (naming the camera and by how far) when `frame.t_us` is outside the
// bounds around `server_now_us` (the server's clock, SystemNowUs).
Status CheckCaptureTime(const FrameMessage& frame, int64_t server_now_us,
                        const CaptureTimeBounds& bounds = {});

std::string Encode(const HelloMessage& m);
std::string Encode(const FrameMessage& m);
std::string Encode(const PongMessage& m);
// jpeg_base64 is written as given (the agent encodes the JPEG).
std::string Encode(const PreviewMessage& m);
std::string Encode(const PingMessage& m);
std::string Encode(const ConfigMessage& m);
std::string Encode(const ErrorMessage& m);
std::string Encode(const StillRequestMessage& m);
std::string Encode(const PoseMessage& m);
std::string Encode(const CamerasMessage& m);
std::string Encode(const ViewMessage& m);
std::string Encode(const ShotMessage& m);

// ---- server -> browser: session and registration events, camera status ----
// `{"type":"session","event":...}` when a session starts or stops (spec
// section 2): the session as GET /api/sessions/{id} shows it (without its
// set-up), with "type" and "event" added.
struct SessionEventMessage {
  std::string event;                                  // "started" or "stopped"
  nlohmann::json session = nlohmann::json::object();  // has at least "id"
};
// Extension: `{"type":"registration","source":...,"fre_mm":...}` after a
// solve; browsers reload the views' P.
struct RegistrationEventMessage {
  std::string source;  // "default", "file" or "solved"
  double fre_mm = 0;
};
Result<SessionEventMessage> ParseSessionEvent(std::string_view text);
Result<RegistrationEventMessage> ParseRegistrationEvent(std::string_view text);
std::string Encode(const SessionEventMessage& m);
// What a client without the instructor token is told: `{"type":"session",
// "event","id","state","mode"}`, no trainee, task, instructor or metrics.
std::string EncodeRedacted(const SessionEventMessage& m);
std::string Encode(const RegistrationEventMessage& m);
// One camera of a `cameras` message; GET /api/cameras adds its calibration.
nlohmann::json CameraStatusToJson(const CameraStatus& status);

}  // namespace station::core
