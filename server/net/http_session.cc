// HTTP sessions and the listener.
#include "server/net/http_session.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cctype>

#include "server/net/agent_session.h"
#include "server/net/live_session.h"

namespace station::server::net {
namespace {
constexpr auto kReadTimeout = std::chrono::seconds(30);
constexpr uint32_t kHeaderLimit = 16 * 1024;
}  // namespace

bool ToHttpRequest(const BeastRequest& in, HttpRequest* out) {
  out->method = std::string(in.method_string());
  out->target = std::string(in.target());
  if (!ParseTarget(out->target, &out->path, &out->query)) return false;
  for (const auto& field : in) {
    std::string name(field.name_string());
    std::transform(name.begin(), name.end(), name.begin(),
                   [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    out->headers[name] = std::string(field.value());
  }
  out->body = in.body();
  return true;
}

HttpSession::HttpSession(tcp::socket&& socket, ServerContext& context)
    : stream_(std::move(socket)), context_(context) {}

void HttpSession::Run() {
  asio::dispatch(stream_.get_executor(),
                 beast::bind_front_handler(&HttpSession::DoRead, shared_from_this()));
}

void HttpSession::Close() {
  asio::post(stream_.get_executor(), [self = shared_from_this()] {
    self->closing_ = true;
    beast::error_code ec;
    self->stream_.socket().shutdown(tcp::socket::shutdown_both, ec);
    self->stream_.close();
  });
}

void HttpSession::DoRead() {
  if (closing_) return;
  parser_.emplace();
  // The body limit is set once the target is known (OnHeader): Beast checks
  // a Content-Length against it while it parses the header, so a limit set
  // here would refuse an upload path's larger body before OnHeader.
  parser_->body_limit(boost::none);
  parser_->header_limit(kHeaderLimit);
  stream_.expires_after(kReadTimeout);
  // The header first: an upload path may allow a larger body than the rest.
  http::async_read_header(stream_, buffer_, *parser_,
                          beast::bind_front_handler(&HttpSession::OnHeader, shared_from_this()));
}

void HttpSession::OnHeader(beast::error_code ec, size_t bytes) {
  if (ec) return OnRead(ec, bytes);
  size_t limit = context_.options.max_request_body_bytes;
  if (context_.body_limit_for) {
    const auto& target = parser_->get().target();
    limit = context_.body_limit_for(std::string_view(target.data(), target.size()));
  }
  // A declared length over the limit is answered now, without reading the body.
  if (const auto length = parser_->content_length(); length && *length > limit)
    return OnRead(http::error::body_limit, bytes);
  parser_->body_limit(limit);  // chunked bodies: counted as they come
  http::async_read(stream_, buffer_, *parser_,
                   beast::bind_front_handler(&HttpSession::OnRead, shared_from_this()));
}

void HttpSession::OnRead(beast::error_code ec, size_t) {
  if (ec == http::error::end_of_stream) return DoShutdown();
  if (ec == http::error::body_limit || ec == http::error::header_limit) {
    HttpRequest none;
    // HTTP-level statuses (413, 405) have no ErrorCode: they answer the request, not a service.
    return Respond(none, ErrorResponse(413, "request too large"), 11, false);
  }
  if (ec) {
    if (ec != beast::error::timeout && ec != asio::error::operation_aborted &&
        ec != asio::error::connection_reset && ec != asio::error::bad_descriptor) {
      spdlog::debug("http: read failed: {}", ec.message());
    }
    return;
  }
  BeastRequest request = parser_->release();
  if (websocket::is_upgrade(request)) return Upgrade(std::move(request));

  context_.metrics->http_requests.fetch_add(1, std::memory_order_relaxed);
  const unsigned version = request.version();
  const bool keep_alive = request.keep_alive();
  HttpRequest req;
  if (!ToHttpRequest(request, &req)) {
    return Respond(req, ErrorResponse(core::Fail("malformed request target")), version, false);
  }
  beast::error_code remote_ec;
  const auto remote = stream_.socket().remote_endpoint(remote_ec);
  if (!remote_ec) req.remote_address = remote.address().to_string();
  Serve(std::move(req), version, keep_alive);
}

void HttpSession::Serve(HttpRequest req, unsigned version, bool keep_alive) {
  Router::Match match = context_.router->Find(req.method, req.path);
  if (match.handler) {
    req.params = std::move(match.params);
    if (match.options.blocking || match.options.queue) {
      // Heavy work goes to the worker pool (or the route's own bounded
      // queue); the answer comes back to this connection's strand.
      auto task = [self = shared_from_this(), handler = match.handler, req = std::move(req),
                   version, keep_alive](bool accepted) mutable {
        HttpResponse response =
            accepted ? Router::Run(*handler, req) : BusyResponse("the server is busy rendering");
        asio::post(self->stream_.get_executor(),
                   [self, req = std::move(req), response = std::move(response), version,
                    keep_alive]() mutable {
                     self->Respond(req, std::move(response), version, keep_alive);
                   });
      };
      if (match.options.queue) return match.options.queue(std::move(task));
      context_.run_blocking([task = std::move(task)]() mutable { task(true); });
      return;
    }
    HttpResponse response = Router::Run(*match.handler, req);
    return Respond(req, std::move(response), version, keep_alive);
  }
  if (match.path_known) {
    return Respond(req, ErrorResponse(405, "method " + req.method + " not allowed on " + req.path),
                   version, keep_alive);
  }
  if (req.method == "GET" || req.method == "HEAD") {
    if (auto file = context_.files->Serve(req.path))
      return Respond(req, std::move(*file), version, keep_alive);
  }
  Respond(req, ErrorResponse(core::NotFound("no such resource: " + req.path)), version, keep_alive);
}

void HttpSession::Upgrade(BeastRequest request) {
  HttpRequest req;
  if (!ToHttpRequest(request, &req)) {
    return Respond(req, ErrorResponse(core::Fail("malformed request target")), request.version(),
                   false);
  }
  if (context_.hub->closing()) {
    return Respond(req, ErrorResponse(core::Unavailable("server shutting down")), request.version(),
                   false);
  }
  stream_.expires_never();  // the WebSocket sets its own timeouts
  if (req.path == "/ws/agent") {
    if (!TokenMatches(context_.options.agent_token, PresentedToken(req))) {
      spdlog::warn("agent upgrade refused: missing or wrong token");
      return Respond(req, ErrorResponse(core::Unauthenticated("missing or wrong agent token")),
                     request.version(), false);
    }
    std::make_shared<AgentSession>(stream_.release_socket(), context_)->Run(std::move(request));
    return;
  }
  if (req.path == "/ws/live") {
    std::make_shared<LiveSession>(stream_.release_socket(), context_)->Run(std::move(request));
    return;
  }
  Respond(req, ErrorResponse(core::NotFound("no WebSocket at " + req.path)), request.version(),
          false);
}

void HttpSession::Respond(const HttpRequest& request, HttpResponse response, unsigned version,
                          bool keep_alive) {
  auto res = std::make_shared<http::response<http::string_body>>(
      static_cast<http::status>(response.status), version);
  res->set(http::field::server, "station-server");
  res->set(http::field::content_type, response.content_type);
  for (const auto& [name, value] : response.headers) res->set(name, value);
  res->keep_alive(keep_alive);
  if (request.method == "HEAD") {
    res->content_length(response.body.size());
  } else {
    res->body() = std::move(response.body);
    res->prepare_payload();
  }
  const bool close = !keep_alive || closing_;
  http::async_write(stream_, *res,
                    [self = shared_from_this(), res, close](beast::error_code ec, size_t bytes) {
                      self->OnWrite(close, ec, bytes);
                    });
}

void HttpSession::OnWrite(bool close, beast::error_code ec, size_t) {
  if (ec) return;
  if (close) return DoShutdown();
  DoRead();
}

void HttpSession::DoShutdown() {
  beast::error_code ec;
  stream_.socket().shutdown(tcp::socket::shutdown_send, ec);
}

Listener::Listener(asio::io_context& ioc, ServerContext& context)
    : ioc_(ioc), acceptor_(asio::make_strand(ioc)), context_(context) {}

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
  });
}

void Listener::DoAccept() {
  acceptor_.async_accept(asio::make_strand(ioc_),
                         beast::bind_front_handler(&Listener::OnAccept, shared_from_this()));
}

void Listener::OnAccept(beast::error_code ec, tcp::socket socket) {
  if (ec == asio::error::operation_aborted || !acceptor_.is_open()) return;
  if (ec) {
    spdlog::warn("http: accept failed: {}", ec.message());
  } else {
    beast::error_code nodelay_ec;
    // Poses are small and latency-critical: no Nagle delay.
    socket.set_option(tcp::no_delay(true), nodelay_ec);
    auto session = std::make_shared<HttpSession>(std::move(socket), context_);
    context_.hub->AddConnection(session);
    session->Run();
  }
  DoAccept();
}

}  // namespace station::server::net
