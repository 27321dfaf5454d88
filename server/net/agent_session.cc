// The agent WebSocket session.
#include "server/net/agent_session.h"

#include <sodium.h>
#include <spdlog/spdlog.h>

#include <chrono>

#include "server/station_server.h"

namespace station::server {
namespace {

// Beast refuses frames above this outright (and closes); below it, messages
// over the spec's 64 KiB are answered with an error and the connection stays.
constexpr size_t kHardMessageLimit = size_t{1} << 20;
constexpr size_t kMaxOutbox = 64;

int64_t SystemNowUs() {
  return std::chrono::duration_cast<std::chrono::microseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

}  // namespace

AgentSession::AgentSession(tcp::socket&& socket, ServerContext& context)
    : ws_(std::move(socket)), context_(context), ping_timer_(ws_.get_executor()) {
  beast::error_code ec;
  const auto endpoint = beast::get_lowest_layer(ws_).socket().remote_endpoint(ec);
  remote_ = ec ? "?" : endpoint.address().to_string() + ":" + std::to_string(endpoint.port());
  context_.metrics->agent_clients.fetch_add(1);
}

AgentSession::~AgentSession() { context_.metrics->agent_clients.fetch_sub(1); }

void AgentSession::Run(BeastRequest request) {
  ws_.set_option(websocket::stream_base::timeout::suggested(beast::role_type::server));
  ws_.set_option(websocket::stream_base::decorator(
      [](websocket::response_type& res) { res.set(http::field::server, "station-server"); }));
  ws_.read_message_max(kHardMessageLimit);
  ws_.async_accept(request, beast::bind_front_handler(&AgentSession::OnAccept, shared_from_this()));
}

void AgentSession::OnAccept(beast::error_code ec) {
  if (ec) {
    spdlog::warn("agent {}: handshake failed: {}", remote_, ec.message());
    return;
  }
  spdlog::info("agent {}: connected", remote_);
  context_.hub->AddConnection(weak_from_this());
  DoRead();
}

void AgentSession::DoRead() {
  ws_.async_read(buffer_, beast::bind_front_handler(&AgentSession::OnRead, shared_from_this()));
}

void AgentSession::OnRead(beast::error_code ec, size_t) {
  if (ec) {
    if (ec != websocket::error::closed && ec != net::error::operation_aborted &&
        ec != net::error::eof) {
      spdlog::info("agent {}: connection ended: {}", remote_, ec.message());
    }
    Finish();
    return;
  }
  const int64_t receipt_us = SteadyNowUs();
  const auto data = buffer_.cdata();
  const std::string_view text(static_cast<const char*>(data.data()), data.size());
  if (!ws_.got_text()) {
    Reject("binary messages are not accepted; send JSON text");
  } else {
    Handle(text, receipt_us);
  }
  buffer_.consume(buffer_.size());
  DoRead();  // also while closing: the read sees the close handshake finish
}

void AgentSession::Handle(std::string_view text, int64_t receipt_us) {
  auto parsed = core::ParseAgentMessage(text, context_.limits);
  if (!parsed.ok()) return Reject(parsed.error().message);
  if (auto* hello = std::get_if<core::HelloMessage>(&*parsed)) return HandleHello(*hello);
  if (!camera_) return Reject("send hello first");
  if (auto* frame = std::get_if<core::FrameMessage>(&*parsed)) {
    if (!IsOwnCamera("frame", frame->camera)) return;
    auto status = IngestFrame(context_, *camera_, std::move(*frame), receipt_us);
    if (!status.ok()) Reject(status.error().message);
    return;
  }
  if (auto* preview = std::get_if<core::PreviewMessage>(&*parsed)) return HandlePreview(*preview);
  if (auto* pong = std::get_if<core::PongMessage>(&*parsed)) {
    const int64_t now_us = SystemNowUs();
    const int64_t round_trip_us = now_us - pong->server_us;
    // A pong for a ping we never sent (or from the far past) says nothing.
    if (round_trip_us < 0 || round_trip_us > 10'000'000) return Reject("pong: unknown server_us");
    // NTP-style: the agent read its clock halfway through the round trip.
    const int64_t offset_us = pong->agent_us - (pong->server_us + round_trip_us / 2);
    context_.registry->OnClockOffset(*camera_, offset_us, round_trip_us);
  }
}

bool AgentSession::IsOwnCamera(const char* kind, const std::string& camera) {
  const std::string& expected = context_.registry->cameras()[*camera_].name();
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
  context_.registry->OnPreview(*camera_, std::move(jpeg), SteadyNowUs());
}

void AgentSession::HandleHello(const core::HelloMessage& hello) {
  if (camera_) return Reject("hello: already received on this connection");
  auto index = context_.registry->IndexOf(hello.camera);
  if (!index)
    return Reject("hello: unknown camera '" + hello.camera + "' (not in the calibration)");
  const core::Camera& c = context_.registry->cameras()[*index];
  if (hello.width != c.width() || hello.height != c.height()) {
    return Reject("hello: camera '" + hello.camera + "' is " + std::to_string(c.width()) + "x" +
                  std::to_string(c.height()) + " in the calibration, not " +
                  std::to_string(hello.width) + "x" + std::to_string(hello.height));
  }
  camera_ = index;
  if (auto previous = context_.hub->SetAgent(*index, weak_from_this())) {
    spdlog::info("agent {}: replaces the previous connection for camera '{}'", remote_,
                 hello.camera);
    previous->Replace();
  }
  context_.registry->OnConnected(*index, hello.fps, hello.agent, SteadyNowUs());
  context_.pipeline->CameraConnected(*index, hello.fps);
  spdlog::info("agent {}: camera '{}' ({}x{} at {} fps, {})", remote_, hello.camera, hello.width,
               hello.height, hello.fps, hello.agent.empty() ? "unnamed agent" : hello.agent);
  SendPing();
  SchedulePing();
}

void AgentSession::Reject(const std::string& message) {
  context_.metrics->frames_rejected.fetch_add(1, std::memory_order_relaxed);
  // Logged once per connection at warning level; a flood stays in debug.
  if (rejected_++ == 0) {
    spdlog::warn("agent {}: rejected a message: {}", remote_, message);
  } else {
    spdlog::debug("agent {}: rejected a message: {}", remote_, message);
  }
  Queue(core::Encode(core::ErrorMessage{message}));
}

void AgentSession::SendPing() { Queue(core::Encode(core::PingMessage{SystemNowUs()})); }

void AgentSession::SchedulePing() {
  ping_timer_.expires_after(std::chrono::milliseconds(context_.options->ping_period_ms));
  ping_timer_.async_wait([self = shared_from_this()](beast::error_code ec) {
    if (ec || self->closing_) return;
    self->SendPing();
    self->SchedulePing();
  });
}

void AgentSession::Send(std::string text) {
  net::post(ws_.get_executor(), [self = shared_from_this(), text = std::move(text)]() mutable {
    self->Queue(std::move(text));
  });
}

void AgentSession::Queue(std::string text) {
  if (closing_) return;
  // Agents get few messages; a full queue means the agent stopped reading,
  // and a ping or error more or less does not matter.
  if (outbox_.size() >= kMaxOutbox) return;
  outbox_.push_back(std::move(text));
  if (!writing_) DoWrite();
}

void AgentSession::DoWrite() {
  writing_ = true;
  ws_.text(true);
  ws_.async_write(net::buffer(outbox_.front()),
                  beast::bind_front_handler(&AgentSession::OnWrite, shared_from_this()));
}

void AgentSession::OnWrite(beast::error_code ec, size_t) {
  writing_ = false;
  outbox_.pop_front();
  if (ec) {
    outbox_.clear();
    return;  // the read side sees the failure and finishes
  }
  if (closing_) return DoClose();
  if (!outbox_.empty()) DoWrite();
}

void AgentSession::Close() {
  net::post(ws_.get_executor(), [self = shared_from_this()] {
    self->StartClose(
        websocket::close_reason(websocket::close_code::going_away, "server shutting down"));
  });
}

void AgentSession::Replace() {
  net::post(ws_.get_executor(), [self = shared_from_this()] {
    self->StartClose(websocket::close_reason(websocket::close_code::policy_error,
                                             "replaced by a newer connection for this camera"));
  });
}

void AgentSession::StartClose(websocket::close_reason reason) {
  if (closing_ || finished_) return;
  closing_ = true;
  close_reason_ = reason;
  ping_timer_.cancel();
  if (!writing_) DoClose();
}

void AgentSession::DoClose() {
  outbox_.clear();
  ws_.async_close(close_reason_, [self = shared_from_this()](beast::error_code) {
    // The pending read completes with `closed` and finishes the session.
  });
}

void AgentSession::Finish() {
  if (finished_) return;
  finished_ = true;
  ping_timer_.cancel();
  if (camera_) {
    context_.registry->OnDisconnected(*camera_);
    if (context_.hub->ClearAgent(*camera_, this)) context_.pipeline->CameraLost(*camera_);
    spdlog::info("agent {}: camera '{}' disconnected", remote_,
                 context_.registry->cameras()[*camera_].name());
  }
}

}  // namespace station::server
