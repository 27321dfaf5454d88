// The browser WebSocket session.
#include "server/net/live_session.h"

#include <spdlog/spdlog.h>

#include <algorithm>

#include "server/station_server.h"

namespace station::server {
namespace {
constexpr size_t kHardMessageLimit = size_t{1} << 20;
// Status and event messages are never dropped, but a client that stopped
// reading cannot make the server hold them without bound either.
constexpr size_t kMaxOutbox = 256;
}  // namespace

LiveSession::LiveSession(tcp::socket&& socket, ServerContext& context)
    : ws_(std::move(socket)), context_(context) {
  beast::error_code ec;
  const auto endpoint = beast::get_lowest_layer(ws_).socket().remote_endpoint(ec);
  remote_ = ec ? "?" : endpoint.address().to_string() + ":" + std::to_string(endpoint.port());
}

LiveSession::~LiveSession() {
  if (counted_) context_.metrics->live_clients.fetch_sub(1);
}

void LiveSession::Run(BeastRequest request) {
  if (context_.options->live_send_buffer_bytes > 0) {
    beast::error_code ec;
    beast::get_lowest_layer(ws_).socket().set_option(
        net::socket_base::send_buffer_size(context_.options->live_send_buffer_bytes), ec);
  }
  ws_.set_option(websocket::stream_base::timeout::suggested(beast::role_type::server));
  ws_.set_option(websocket::stream_base::decorator(
      [](websocket::response_type& res) { res.set(http::field::server, "station-server"); }));
  ws_.read_message_max(kHardMessageLimit);
  ws_.async_accept(request, beast::bind_front_handler(&LiveSession::OnAccept, shared_from_this()));
}

void LiveSession::OnAccept(beast::error_code ec) {
  if (ec) {
    spdlog::warn("live {}: handshake failed: {}", remote_, ec.message());
    return;
  }
  spdlog::debug("live {}: connected", remote_);
  context_.metrics->live_clients.fetch_add(1);
  counted_ = true;  // from here on the destructor balances the gauge
  context_.hub->AddConnection(weak_from_this());
  context_.hub->AddLive(weak_from_this());
  if (context_.cameras_message) {
    Queue({std::make_shared<const std::string>(context_.cameras_message()), false});
  }
  DoRead();
}

void LiveSession::DoRead() {
  ws_.async_read(buffer_, beast::bind_front_handler(&LiveSession::OnRead, shared_from_this()));
}

void LiveSession::OnRead(beast::error_code ec, size_t) {
  if (ec) {
    context_.hub->RemoveLive(this);
    return;
  }
  const auto data = buffer_.cdata();
  const std::string_view text(static_cast<const char*>(data.data()), data.size());
  auto parsed = core::ParseBrowserMessage(text, context_.limits);
  buffer_.consume(buffer_.size());
  if (!parsed.ok()) {
    spdlog::debug("live {}: rejected a message: {}", remote_, parsed.error().message);
    Queue({std::make_shared<const std::string>(
               core::Encode(core::ErrorMessage{parsed.error().message})),
           false});
  } else if (context_.on_live_message) {
    context_.on_live_message(*parsed);
  }
  DoRead();
}

void LiveSession::Send(std::shared_ptr<const std::string> text, bool droppable) {
  net::post(ws_.get_executor(),
            [self = shared_from_this(), text = std::move(text), droppable]() mutable {
              self->Queue({std::move(text), droppable});
            });
}

void LiveSession::Queue(Outgoing message) {
  if (closing_) return;
  const size_t capacity = context_.options->live_queue_capacity;
  const size_t first_queued = writing_ ? 1 : 0;  // never touch the one in flight
  if (outbox_.size() - first_queued >= capacity) {
    // Drop the oldest waiting pose; if only status messages wait, a new pose
    // is the one to go.
    auto victim = std::find_if(outbox_.begin() + static_cast<std::ptrdiff_t>(first_queued),
                               outbox_.end(), [](const Outgoing& o) { return o.droppable; });
    if (victim != outbox_.end()) {
      outbox_.erase(victim);
      context_.metrics->live_dropped.fetch_add(1, std::memory_order_relaxed);
    } else if (message.droppable) {
      context_.metrics->live_dropped.fetch_add(1, std::memory_order_relaxed);
      return;
    } else if (outbox_.size() >= kMaxOutbox) {
      return;
    }
  }
  outbox_.push_back(std::move(message));
  if (!writing_) DoWrite();
}

void LiveSession::DoWrite() {
  writing_ = true;
  ws_.text(true);
  ws_.async_write(net::buffer(*outbox_.front().text),
                  beast::bind_front_handler(&LiveSession::OnWrite, shared_from_this()));
}

void LiveSession::OnWrite(beast::error_code ec, size_t) {
  writing_ = false;
  outbox_.pop_front();
  if (ec) {
    outbox_.clear();
    return;
  }
  if (closing_) return DoClose();
  if (!outbox_.empty()) DoWrite();
}

void LiveSession::Close() {
  net::post(ws_.get_executor(), [self = shared_from_this()] {
    if (self->closing_) return;
    self->closing_ = true;
    self->context_.hub->RemoveLive(self.get());
    if (!self->writing_) self->DoClose();
  });
}

void LiveSession::DoClose() {
  outbox_.clear();
  ws_.async_close(
      websocket::close_reason(websocket::close_code::going_away, "server shutting down"),
      [self = shared_from_this()](beast::error_code) {});
}

}  // namespace station::server
