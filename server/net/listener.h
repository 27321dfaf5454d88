// Accepts connections under the connection caps, backing off when accept
// fails (out of file descriptors), and starts an HttpSession for each.
#pragma once

#include <chrono>
#include <memory>
#include <string>

#include "server/net/beast.h"
#include "server/net/connection_limiter.h"
#include "server/net/server_context.h"

namespace station::server::net {

struct ListenerOptions {
  size_t max_connections = 512;              // open at once, WebSockets included
  size_t max_connections_per_address = 128;  // from one client address
  // After a failed accept: wait this long (doubling to max) before the next,
  // so that running out of descriptors is no busy loop.
  std::chrono::milliseconds accept_backoff{50};
  std::chrono::milliseconds max_accept_backoff{1000};
};

class Listener : public std::enable_shared_from_this<Listener> {
 public:
  Listener(asio::io_context& ioc, ServerContext& context, ListenerOptions options = {});
  core::Status Open(const std::string& address, uint16_t port);
  void Run();
  void Stop();  // stops accepting (thread-safe)
  uint16_t port() const { return port_; }
  size_t open_connections() const { return limiter_.open(); }

 private:
  void DoAccept();
  void OnAccept(beast::error_code ec, tcp::socket socket);
  void Start(tcp::socket socket);

  asio::io_context& ioc_;
  tcp::acceptor acceptor_;
  asio::steady_timer backoff_timer_;
  ServerContext& context_;
  ListenerOptions options_;
  ConnectionLimiter limiter_;
  std::chrono::milliseconds backoff_{0};
  uint16_t port_ = 0;
};

}  // namespace station::server::net
