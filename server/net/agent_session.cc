// The agent WebSocket session.
#include "server/net/agent_session.h"

#include <sodium.h>
#include <spdlog/spdlog.h>

#include <chrono>

#include "core/io/clock.h"

namespace station::server::net {
namespace {

// Agents get few messages; a full queue means the agent stopped reading, and
// a ping or error more or less does not matter.
constexpr size_t kMaxOutbox = 64;

}  // namespace

AgentSession::AgentSession(AcceptedStream&& accepted, ServerContext& context)
    : WebSocketSession(std::move(accepted), context, "agent"), ping_timer_(executor()) {
  context.metrics->agent_clients.fetch_add(1);
}

AgentSession::~AgentSession() { context().metrics->agent_clients.fetch_sub(1); }

std::shared_ptr<AgentSession> AgentSession::SharedSelf() {
  return std::static_pointer_cast<AgentSession>(shared_from_this());
}

void AgentSession::OnOpen() {
  spdlog::info("agent {}: connected", remote());
  context().hub->AddConnection(std::weak_ptr<Connection>(SharedSelf()));
  DoRead();
}

void AgentSession::OnMessage(std::string_view text, bool is_text) {
  const int64_t receipt_us = core::SteadyNowUs();
  if (!is_text) return Reject("binary messages are not accepted; send JSON text");
  Handle(text, receipt_us);
}

void AgentSession::OnEnded(beast::error_code ec) {
  if (ec != websocket::error::closed && ec != asio::error::operation_aborted &&
      ec != asio::error::eof) {
    spdlog::info("agent {}: connection ended: {}", remote(), ec.message());
  }
  ping_timer_.cancel();
  if (camera_) {
    context().registry->OnDisconnected(*camera_);
    if (context().hub->ClearAgent(*camera_, this)) {
      context().pipeline->CameraLost(*camera_);
      context().agent_configs->OnDisconnected(*camera_);
    }
    spdlog::info("agent {}: camera '{}' disconnected", remote(),
                 context().registry->Name(*camera_));
  }
}

void AgentSession::Handle(std::string_view text, int64_t receipt_us) {
  auto parsed = core::ParseAgentMessage(text, context().limits);
  if (!parsed.ok()) {
    // Not a core message: perhaps an extension beside them (colour tuning);
    // looked for only here, so frames are parsed once.
    if (auto reply = core::ParseAgentReply(text, context().limits)) return HandleReply(*reply);
    return Reject(parsed.error().message);
  }
  if (auto* hello = std::get_if<core::HelloMessage>(&*parsed)) return HandleHello(*hello);
  if (!camera_) return Reject("send hello first");
  if (auto* frame = std::get_if<core::FrameMessage>(&*parsed)) {
    if (!IsOwnCamera("frame", frame->camera)) return;
    // Before the synchroniser: one frame stamped far ahead would make every
    // later frame of every camera late until the clock caught up.
    if (auto in_time = core::CheckCaptureTime(*frame, core::SystemNowUs()); !in_time.ok()) {
      context().metrics->frames_clock_refused.fetch_add(1, std::memory_order_relaxed);
      return Reject(in_time.error().message);
    }
    auto status = IngestFrame(context(), *camera_, std::move(*frame), receipt_us);
    if (!status.ok()) Reject(status.error().message);
    return;
  }
  if (auto* preview = std::get_if<core::PreviewMessage>(&*parsed)) return HandlePreview(*preview);
  if (auto* pong = std::get_if<core::PongMessage>(&*parsed)) HandlePong(*pong);
}

void AgentSession::HandleReply(const core::Result<core::AgentReply>& reply) {
  if (!reply.ok()) return Reject(reply.error().message);
  if (!camera_) return Reject("send hello first");
  if (const auto* config = std::get_if<core::AgentConfigMessage>(&*reply)) {
    if (!IsOwnCamera("config", config->camera)) return;
    context().agent_configs->OnConfig(*camera_, *config, core::SteadyNowUs());
    return;
  }
  const auto& error = std::get<core::AgentErrorMessage>(*reply);
  // Not answered: an error about an error would bounce between the two.
  spdlog::warn("agent {}: camera '{}' reports: {}", remote(), context().registry->Name(*camera_),
               error.message);
  context().agent_configs->OnError(*camera_, error);
}

void AgentSession::HandlePong(const core::PongMessage& pong) {
  const int64_t now_us = core::SystemNowUs();
  const int64_t round_trip_us = now_us - pong.server_us;
  // A pong for a ping we never sent (or from the far past) says nothing.
  if (round_trip_us < 0 || round_trip_us > 10'000'000) return Reject("pong: unknown server_us");
  // NTP-style: the agent read its clock halfway through the round trip.
  const int64_t offset_us = pong.agent_us - (pong.server_us + round_trip_us / 2);
  context().registry->OnClockOffset(*camera_, offset_us, round_trip_us);
}

bool AgentSession::IsOwnCamera(const char* kind, const std::string& camera) {
  const std::string expected = context().registry->Name(*camera_);
  if (camera == expected) return true;
  Reject(std::string(kind) + ": camera '" + camera + "' but this connection said hello for '" +
         expected + "'");
  return false;
}

void AgentSession::HandlePreview(const core::PreviewMessage& preview) {
  if (!IsOwnCamera("preview", preview.camera)) return;
  std::string jpeg(preview.jpeg_base64.size() / 4 * 3, '\0');
  size_t length = 0;
  if (sodium_base642bin(reinterpret_cast<unsigned char*>(jpeg.data()), jpeg.size(),
                        preview.jpeg_base64.data(), preview.jpeg_base64.size(), nullptr, &length,
                        nullptr, sodium_base64_VARIANT_ORIGINAL) != 0) {
    return Reject("preview: jpeg_base64 is not valid base64");
  }
  jpeg.resize(length);
  context().registry->OnPreview(*camera_, std::move(jpeg), core::SteadyNowUs());
}

void AgentSession::HandleHello(const core::HelloMessage& hello) {
  if (camera_) return Reject("hello: already received on this connection");
  auto index = context().registry->Admit(hello);
  if (!index.ok()) return Reject(index.error().message);
  camera_ = *index;
  if (auto previous = context().hub->SetAgent(*index, std::weak_ptr<AgentLink>(SharedSelf()))) {
    spdlog::info("agent {}: replaces the previous connection for camera '{}'", remote(),
                 hello.camera);
    previous->Replace();
  }
  context().registry->OnConnected(*index, hello, core::SteadyNowUs());
  context().pipeline->CameraConnected(*index, hello.fps);
  spdlog::info("agent {}: camera '{}' ({}x{} at {} fps, {})", remote(), hello.camera, hello.width,
               hello.height, hello.fps, hello.agent.empty() ? "unnamed agent" : hello.agent);
  if (!context().registry->Calibrated(*index)) {
    // Kept, not refused: the set-up captures record it (a new camera is
    // calibrated from its own frames), and the agent is told why it is not tracked.
    spdlog::info("agent {}: camera '{}' is not in the calibration in force", remote(),
                 hello.camera);
    QueueText(core::Encode(core::ErrorMessage{
        "hello: camera '" + hello.camera +
        "' is not in the calibration in force: its frames are recorded by set-up captures "
        "but not tracked until a calibration with it is accepted"}));
  }
  SendPing();
  SchedulePing();
}

void AgentSession::Reject(const std::string& message) {
  context().metrics->frames_rejected.fetch_add(1, std::memory_order_relaxed);
  // Logged once per connection at warning level; a flood stays in debug.
  if (rejected_++ == 0) {
    spdlog::warn("agent {}: rejected a message: {}", remote(), message);
  } else {
    spdlog::debug("agent {}: rejected a message: {}", remote(), message);
  }
  QueueText(core::Encode(core::ErrorMessage{message}));
}

void AgentSession::QueueText(std::string text) {
  Queue({std::make_shared<const std::string>(std::move(text)), false});
}

void AgentSession::SendPing() { QueueText(core::Encode(core::PingMessage{core::SystemNowUs()})); }

void AgentSession::SchedulePing() {
  ping_timer_.expires_after(std::chrono::milliseconds(context().options.ping_period_ms));
  ping_timer_.async_wait([self = SharedSelf()](beast::error_code ec) {
    if (ec || self->closing()) return;
    self->SendPing();
    self->SchedulePing();
  });
}

bool AgentSession::Admit(const Outgoing&) { return queued() < kMaxOutbox; }

void AgentSession::Send(std::string text) {
  Post({std::make_shared<const std::string>(std::move(text)), false});
}

void AgentSession::Close() {
  PostClose(websocket::close_reason(websocket::close_code::going_away, "server shutting down"));
}

void AgentSession::Replace() {
  PostClose(websocket::close_reason(websocket::close_code::policy_error,
                                    "replaced by a newer connection for this camera"));
}

void AgentSession::OnClosing() { ping_timer_.cancel(); }

}  // namespace station::server::net
