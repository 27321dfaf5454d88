// The WebSocket session base: accept, read loop, bounded write queue, close.
#include "server/net/websocket_session.h"

#include <spdlog/spdlog.h>

#include <algorithm>

namespace station::server::net {
namespace {
// Beast refuses frames above this outright (and closes); below it, messages
// over the spec's 64 KiB are answered with an error and the connection stays.
constexpr size_t kHardMessageLimit = size_t{1} << 20;
}  // namespace

WebSocketSession::WebSocketSession(tcp::socket&& socket, ServerContext& context, const char* kind)
    : ws_(std::move(socket)), context_(context), kind_(kind) {
  beast::error_code ec;
  const auto endpoint = beast::get_lowest_layer(ws_).socket().remote_endpoint(ec);
  remote_ = ec ? "?" : endpoint.address().to_string() + ":" + std::to_string(endpoint.port());
}

void WebSocketSession::Run(BeastRequest request) {
  ws_.set_option(websocket::stream_base::timeout::suggested(beast::role_type::server));
  ws_.set_option(websocket::stream_base::decorator(
      [](websocket::response_type& res) { res.set(http::field::server, "station-server"); }));
  ws_.read_message_max(kHardMessageLimit);
  ws_.async_accept(request,
                   beast::bind_front_handler(&WebSocketSession::OnAccept, shared_from_this()));
}

void WebSocketSession::OnAccept(beast::error_code ec) {
  if (ec) {
    spdlog::warn("{} {}: handshake failed: {}", kind_, remote_, ec.message());
    return;
  }
  OnOpen();
}

void WebSocketSession::DoRead() {
  ws_.async_read(buffer_, beast::bind_front_handler(&WebSocketSession::OnRead, shared_from_this()));
}

void WebSocketSession::OnRead(beast::error_code ec, size_t) {
  if (ec) {
    ended_ = true;
    OnEnded(ec);
    return;
  }
  const auto data = buffer_.cdata();
  OnMessage(std::string_view(static_cast<const char*>(data.data()), data.size()), ws_.got_text());
  buffer_.consume(buffer_.size());
  DoRead();  // also while closing: the read sees the close handshake finish
}

void WebSocketSession::Post(Outgoing message) {
  asio::post(ws_.get_executor(),
             [self = shared_from_this(), message = std::move(message)]() mutable {
               self->Queue(std::move(message));
             });
}

void WebSocketSession::Queue(Outgoing message) {
  if (closing_ || !Admit(message)) return;
  outbox_.push_back(std::move(message));
  if (!writing_) DoWrite();
}

bool WebSocketSession::DropOldestDroppable() {
  const auto first_waiting = outbox_.begin() + (writing_ ? 1 : 0);
  auto victim =
      std::find_if(first_waiting, outbox_.end(), [](const Outgoing& o) { return o.droppable; });
  if (victim == outbox_.end()) return false;
  outbox_.erase(victim);
  return true;
}

void WebSocketSession::DoWrite() {
  writing_ = true;
  ws_.text(true);
  ws_.async_write(asio::buffer(*outbox_.front().text),
                  beast::bind_front_handler(&WebSocketSession::OnWrite, shared_from_this()));
}

void WebSocketSession::OnWrite(beast::error_code ec, size_t) {
  writing_ = false;
  outbox_.pop_front();
  if (ec) {
    outbox_.clear();
    return;  // the read side sees the failure and ends
  }
  if (closing_) return DoClose();
  if (!outbox_.empty()) DoWrite();
}

void WebSocketSession::PostClose(websocket::close_reason reason) {
  asio::post(ws_.get_executor(), [self = shared_from_this(), reason] { self->StartClose(reason); });
}

void WebSocketSession::StartClose(websocket::close_reason reason) {
  if (closing_ || ended_) return;
  closing_ = true;
  close_reason_ = reason;
  OnClosing();
  if (!writing_) DoClose();
}

void WebSocketSession::DoClose() {
  outbox_.clear();
  ws_.async_close(close_reason_, [self = shared_from_this()](beast::error_code) {
    // The pending read completes with `closed` and ends the session.
  });
}

}  // namespace station::server::net
