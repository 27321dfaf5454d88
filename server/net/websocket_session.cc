// The WebSocket session base: accept, read loop, bounded write queue, close.
#include "server/net/websocket_session.h"

#include <spdlog/spdlog.h>

#include <algorithm>

namespace station::server::net {
namespace {
// Beast refuses frames above this outright (and closes); below it, messages
// over the spec's 64 KiB are answered with an error and the connection stays.
constexpr size_t kHardMessageLimit = size_t{1} << 20;

using PlainWs = websocket::stream<beast::tcp_stream>;
using TlsWs = websocket::stream<TlsStream>;

// The WebSocket over whichever stream the HTTP session had.
std::variant<PlainWs, TlsWs> MakeWebSocket(AnyStream&& stream) {
  if (auto* tls = std::get_if<TlsStream>(&stream))
    return std::variant<PlainWs, TlsWs>(std::in_place_type<TlsWs>, std::move(*tls));
  return std::variant<PlainWs, TlsWs>(std::in_place_type<PlainWs>,
                                      std::move(std::get<beast::tcp_stream>(stream)));
}

}  // namespace

WebSocketSession::WebSocketSession(AcceptedStream&& accepted, ServerContext& context,
                                   const char* kind)
    : ws_(MakeWebSocket(std::move(accepted.stream))),
      slot_(std::move(accepted.slot)),
      context_(context),
      kind_(kind) {
  beast::error_code ec;
  const auto endpoint = socket().remote_endpoint(ec);
  remote_ = ec ? "?" : endpoint.address().to_string() + ":" + std::to_string(endpoint.port());
}

asio::any_io_executor WebSocketSession::executor() {
  return Visit([](auto& ws) -> asio::any_io_executor { return ws.get_executor(); });
}

tcp::socket& WebSocketSession::socket() {
  return Visit([](auto& ws) -> tcp::socket& { return beast::get_lowest_layer(ws).socket(); });
}

void WebSocketSession::Run(BeastRequest request) {
  Visit([&](auto& ws) {
    ws.set_option(websocket::stream_base::timeout::suggested(beast::role_type::server));
    ws.set_option(websocket::stream_base::decorator(
        [](websocket::response_type& res) { res.set(http::field::server, "station-server"); }));
    ws.read_message_max(kHardMessageLimit);
    ws.async_accept(request,
                    beast::bind_front_handler(&WebSocketSession::OnAccept, shared_from_this()));
  });
}

void WebSocketSession::OnAccept(beast::error_code ec) {
  if (ec) {
    spdlog::warn("{} {}: handshake failed: {}", kind_, remote_, ec.message());
    return;
  }
  OnOpen();
}

void WebSocketSession::DoRead() {
  Visit([&](auto& ws) {
    ws.async_read(buffer_,
                  beast::bind_front_handler(&WebSocketSession::OnRead, shared_from_this()));
  });
}

void WebSocketSession::OnRead(beast::error_code ec, size_t) {
  if (ec) {
    ended_ = true;
    OnEnded(ec);
    return;
  }
  const auto data = buffer_.cdata();
  OnMessage(std::string_view(static_cast<const char*>(data.data()), data.size()),
            Visit([](auto& ws) { return ws.got_text(); }));
  buffer_.consume(buffer_.size());
  DoRead();  // also while closing: the read sees the close handshake finish
}

void WebSocketSession::Post(Outgoing message) {
  asio::post(executor(), [self = shared_from_this(), message = std::move(message)]() mutable {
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
  Visit([&](auto& ws) {
    ws.text(true);
    ws.async_write(asio::buffer(*outbox_.front().text),
                   beast::bind_front_handler(&WebSocketSession::OnWrite, shared_from_this()));
  });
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
  asio::post(executor(), [self = shared_from_this(), reason] { self->StartClose(reason); });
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
  Visit([&](auto& ws) {
    ws.async_close(close_reason_, [self = shared_from_this()](beast::error_code) {
      // The pending read completes with `closed` and ends the session.
    });
  });
}

}  // namespace station::server::net
