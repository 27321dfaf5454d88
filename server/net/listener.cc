// The listener: caps, back-off, TLS or plain streams.
#include "server/net/listener.h"

#include <spdlog/spdlog.h>

#include <algorithm>

#include "server/net/http_session.h"
#include "server/net/stream.h"

namespace station::server::net {

Listener::Listener(asio::io_context& ioc, ServerContext& context, ListenerOptions options)
    : ioc_(ioc),
      acceptor_(asio::make_strand(ioc)),
      backoff_timer_(acceptor_.get_executor()),
      context_(context),
      options_(options),
      limiter_(options.max_connections, options.max_connections_per_address) {}

core::Status Listener::Open(const std::string& address, uint16_t port) {
  beast::error_code ec;
  const auto addr = asio::ip::make_address(address, ec);
  if (ec) return core::Fail("--bind: '" + address + "' is not an IP address");
  const tcp::endpoint endpoint(addr, port);
  acceptor_.open(endpoint.protocol(), ec);
  if (!ec) acceptor_.set_option(asio::socket_base::reuse_address(true), ec);
  if (!ec) acceptor_.bind(endpoint, ec);
  if (!ec) acceptor_.listen(asio::socket_base::max_listen_connections, ec);
  if (ec) {
    return core::Fail("cannot listen on " + address + ":" + std::to_string(port) + ": " +
                      ec.message());
  }
  port_ = acceptor_.local_endpoint(ec).port();
  return core::OkStatus();
}

void Listener::Run() {
  asio::dispatch(acceptor_.get_executor(),
                 beast::bind_front_handler(&Listener::DoAccept, shared_from_this()));
}

void Listener::Stop() {
  asio::post(acceptor_.get_executor(), [self = shared_from_this()] {
    beast::error_code ec;
    self->acceptor_.close(ec);
    self->backoff_timer_.cancel();
  });
}

void Listener::DoAccept() {
  acceptor_.async_accept(asio::make_strand(ioc_),
                         beast::bind_front_handler(&Listener::OnAccept, shared_from_this()));
}

void Listener::OnAccept(beast::error_code ec, tcp::socket socket) {
  if (ec == asio::error::operation_aborted || !acceptor_.is_open()) return;
  if (!ec) {
    backoff_ = std::chrono::milliseconds(0);
    Start(std::move(socket));
    return DoAccept();
  }
  // Out of descriptors (EMFILE/ENFILE) or memory: accepting again at once
  // fails again at once. Wait, longer each time, for connections to close.
  context_.metrics->accept_errors.fetch_add(1, std::memory_order_relaxed);
  backoff_ = std::clamp(backoff_ * 2, options_.accept_backoff, options_.max_accept_backoff);
  spdlog::warn("http: accept failed: {}; accepting again in {} ms", ec.message(), backoff_.count());
  backoff_timer_.expires_after(backoff_);
  backoff_timer_.async_wait([self = shared_from_this()](beast::error_code timer_ec) {
    if (!timer_ec && self->acceptor_.is_open()) self->DoAccept();
  });
}

void Listener::Start(tcp::socket socket) {
  beast::error_code ec;
  const auto remote = socket.remote_endpoint(ec);
  auto slot = ec ? nullptr : limiter_.TryAcquire(remote.address().to_string());
  if (!slot) {
    // Over a cap: closed at once, before any byte is read (no answer: an
    // answer would need the very resources the cap protects).
    context_.metrics->connections_refused.fetch_add(1, std::memory_order_relaxed);
    spdlog::debug("http: refused a connection from {}: connection cap reached",
                  ec ? "?" : remote.address().to_string());
    socket.close(ec);
    return;
  }
  // Poses are small and latency-critical: no Nagle delay.
  socket.set_option(tcp::no_delay(true), ec);
  AcceptedStream accepted{
      context_.tls ? AnyStream(std::in_place_type<TlsStream>, std::move(socket), *context_.tls)
                   : AnyStream(std::in_place_type<beast::tcp_stream>, std::move(socket)),
      std::move(slot)};
  auto session = std::make_shared<HttpSession>(std::move(accepted), context_);
  context_.hub->AddConnection(session);
  session->Run();
}

}  // namespace station::server::net
