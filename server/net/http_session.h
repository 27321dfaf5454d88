// One HTTP connection (plain or TLS): reads requests, answers REST routes
// and static files, and hands WebSocket upgrades to the agent or live
// sessions. Every request passes the Host allow-list first; upgrades the
// Origin rule; every response carries the security headers.
#pragma once

#include <memory>
#include <optional>
#include <string>

#include "server/net/beast.h"
#include "server/net/hub.h"
#include "server/net/server_context.h"
#include "server/net/stream.h"

namespace station::server::net {

class HttpSession : public Connection, public std::enable_shared_from_this<HttpSession> {
 public:
  HttpSession(AcceptedStream&& accepted, ServerContext& context);
  void Run();  // the TLS handshake first, when TLS
  void Close() override;

 private:
  void OnHandshake(beast::error_code ec);
  void DoRead();
  void OnHeader(beast::error_code ec, size_t bytes);
  void OnRead(beast::error_code ec, size_t bytes);
  // Host allow-list passed: an upgrade, a route, a static file, or 404.
  void Dispatch(BeastRequest request);
  void Serve(HttpRequest request, unsigned version, bool keep_alive);
  void Upgrade(BeastRequest request);
  // Answers a refused agent upgrade after failed_upgrade_delay_ms.
  void RefuseLater(HttpRequest request, HttpResponse response, unsigned version);
  void Respond(const HttpRequest& request, HttpResponse response, unsigned version,
               bool keep_alive);
  void OnWrite(bool close, beast::error_code ec, size_t bytes);
  void DoShutdown();
  beast::tcp_stream& tcp() { return TcpOf(accepted_.stream); }

  AcceptedStream accepted_;  // moved to the WebSocket session by an upgrade
  // The connection's strand, kept apart: a moved-from stream has none.
  asio::any_io_executor executor_;
  beast::flat_buffer buffer_;
  std::optional<http::request_parser<http::string_body>> parser_;
  std::optional<asio::steady_timer> refusal_timer_;
  ServerContext& context_;
  std::string host_;  // the Host header of the request being served
  bool closing_ = false;
  bool upgraded_ = false;  // accepted_ is gone
};

}  // namespace station::server::net
