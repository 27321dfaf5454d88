// The browser WebSocket session.
#include "server/net/live_session.h"

#include <spdlog/spdlog.h>

namespace station::server::net {
namespace {
// Status and event messages are never dropped, but a client that stopped
// reading cannot make the server hold them without bound either.
constexpr size_t kMaxOutbox = 256;
}  // namespace

LiveSession::LiveSession(AcceptedStream&& accepted, ServerContext& context)
    : WebSocketSession(std::move(accepted), context, "live") {
  if (context.options.live_send_buffer_bytes > 0) {
    beast::error_code ec;
    this->socket().set_option(
        asio::socket_base::send_buffer_size(context.options.live_send_buffer_bytes), ec);
  }
}

LiveSession::~LiveSession() {
  if (counted_) context().metrics->live_clients.fetch_sub(1);
}

std::shared_ptr<LiveSession> LiveSession::SharedSelf() {
  return std::static_pointer_cast<LiveSession>(shared_from_this());
}

void LiveSession::OnOpen() {
  spdlog::debug("live {}: connected", remote());
  context().metrics->live_clients.fetch_add(1);
  counted_ = true;  // from here on the destructor balances the gauge
  context().hub->AddConnection(std::weak_ptr<Connection>(SharedSelf()));
  context().hub->AddLive(std::weak_ptr<LiveClient>(SharedSelf()));
  if (context().cameras_message) {
    Queue({std::make_shared<const std::string>(context().cameras_message()), false});
  }
  DoRead();
}

void LiveSession::OnMessage(std::string_view text, bool) {
  auto parsed = core::ParseBrowserMessage(text, context().limits);
  if (!parsed.ok()) {
    spdlog::debug("live {}: rejected a message: {}", remote(), parsed.error().message);
    Queue({std::make_shared<const std::string>(
               core::Encode(core::ErrorMessage{parsed.error().message})),
           false});
  } else if (context().on_live_message) {
    context().on_live_message(*parsed);
  }
}

void LiveSession::OnEnded(beast::error_code) { context().hub->RemoveLive(this); }

bool LiveSession::Admit(const Outgoing& message) {
  if (waiting() < context().options.live_queue_capacity) return true;
  // Drop the oldest waiting pose; if only status messages wait, a new pose is
  // the one to go.
  if (DropOldestDroppable()) {
    context().metrics->live_dropped.fetch_add(1, std::memory_order_relaxed);
    return true;
  }
  if (message.droppable) {
    context().metrics->live_dropped.fetch_add(1, std::memory_order_relaxed);
    return false;
  }
  return queued() < kMaxOutbox;
}

void LiveSession::Send(std::shared_ptr<const std::string> text, bool droppable) {
  Post({std::move(text), droppable});
}

void LiveSession::Close() {
  PostClose(websocket::close_reason(websocket::close_code::going_away, "server shutting down"));
}

void LiveSession::OnClosing() { context().hub->RemoveLive(this); }

}  // namespace station::server::net
