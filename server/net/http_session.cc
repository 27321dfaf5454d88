// HTTP sessions over plain TCP or TLS.
#include "server/net/http_session.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cctype>
#include <chrono>

#include "server/net/agent_session.h"
#include "server/net/live_session.h"
#include "server/net/request_checks.h"

namespace station::server::net {
namespace {
constexpr uint32_t kHeaderLimit = 16 * 1024;

std::chrono::milliseconds Ms(int64_t ms) { return std::chrono::milliseconds(ms); }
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

HttpSession::HttpSession(AcceptedStream&& accepted, ServerContext& context)
    : accepted_(std::move(accepted)),
      executor_(TcpOf(accepted_.stream).get_executor()),
      context_(context) {}

void HttpSession::Run() {
  asio::dispatch(executor_, [self = shared_from_this()] {
    auto* tls = std::get_if<TlsStream>(&self->accepted_.stream);
    if (!tls) return self->DoRead();
    // The handshake is part of the first request: same deadline.
    self->tcp().expires_after(Ms(self->context_.options.read_timeout_ms));
    tls->async_handshake(ssl::stream_base::server,
                         beast::bind_front_handler(&HttpSession::OnHandshake, self));
  });
}

void HttpSession::OnHandshake(beast::error_code ec) {
  if (ec) {
    spdlog::debug("https: TLS handshake failed: {}", ec.message());
    return;
  }
  DoRead();
}

void HttpSession::Close() {
  asio::post(executor_, [self = shared_from_this()] {
    self->closing_ = true;
    if (self->upgraded_) return;  // the WebSocket session closes itself
    if (self->refusal_timer_) self->refusal_timer_->cancel();
    beast::error_code ec;
    self->tcp().socket().shutdown(tcp::socket::shutdown_both, ec);
    self->tcp().close();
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
  // One deadline for header and body together: a client trickling bytes
  // (slow-loris) cannot extend it.
  tcp().expires_after(Ms(context_.options.read_timeout_ms));
  // The header first: an upload path may allow a larger body than the rest.
  std::visit(
      [&](auto& stream) {
        http::async_read_header(
            stream, buffer_, *parser_,
            beast::bind_front_handler(&HttpSession::OnHeader, shared_from_this()));
      },
      accepted_.stream);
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
  std::visit(
      [&](auto& stream) {
        http::async_read(stream, buffer_, *parser_,
                         beast::bind_front_handler(&HttpSession::OnRead, shared_from_this()));
      },
      accepted_.stream);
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
  // The handler's own time is no read and no write (its answer gets the
  // write deadline in Respond).
  tcp().expires_never();
  Dispatch(parser_->release());
}

void HttpSession::Dispatch(BeastRequest request) {
  host_ = std::string(request[http::field::host]);
  if (!HostAllowed(host_, context_.options.allowed_hosts)) {
    context_.metrics->requests_refused.fetch_add(1, std::memory_order_relaxed);
    spdlog::warn("http: refused a request for Host '{}' (not one of this station's names)", host_);
    HttpRequest none;
    return Respond(none,
                   ErrorResponse(403, "Host '" + host_ +
                                          "' is not a name of this station (start the server "
                                          "with --allow-host NAME to add it)"),
                   request.version(), false);
  }
  if (websocket::is_upgrade(request)) return Upgrade(std::move(request));

  context_.metrics->http_requests.fetch_add(1, std::memory_order_relaxed);
  const unsigned version = request.version();
  const bool keep_alive = request.keep_alive();
  HttpRequest req;
  if (!ToHttpRequest(request, &req)) {
    return Respond(req, ErrorResponse(core::Fail("malformed request target")), version, false);
  }
  beast::error_code remote_ec;
  const auto remote = tcp().socket().remote_endpoint(remote_ec);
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
        asio::post(self->executor_, [self, req = std::move(req), response = std::move(response),
                                     version, keep_alive]() mutable {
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
  const unsigned version = request.version();
  if (!ToHttpRequest(request, &req)) {
    return Respond(req, ErrorResponse(core::Fail("malformed request target")), version, false);
  }
  // Spec section 6: a page of another site may open WebSockets to any host
  // the browser reaches; its Origin gives it away.
  if (!OriginAllowed(req.Header("origin"), host_)) {
    context_.metrics->requests_refused.fetch_add(1, std::memory_order_relaxed);
    spdlog::warn("{}: refused an upgrade from Origin '{}' (not this server, Host '{}')", req.path,
                 req.Header("origin"), host_);
    return Respond(req,
                   ErrorResponse(403, "Origin '" + req.Header("origin") +
                                          "' does not match this server's host"),
                   version, false);
  }
  if (context_.hub->closing()) {
    return Respond(req, ErrorResponse(core::Unavailable("server shutting down")), version, false);
  }
  if (req.path == "/ws/agent") {
    if (!TokenMatches(context_.options.agent_token, PresentedToken(req))) {
      spdlog::warn("agent upgrade refused: missing or wrong token");
      return RefuseLater(std::move(req),
                         ErrorResponse(core::Unauthenticated("missing or wrong agent token")),
                         version);
    }
    tcp().expires_never();  // the WebSocket sets its own timeouts
    upgraded_ = true;
    std::make_shared<AgentSession>(std::move(accepted_), context_)->Run(std::move(request));
    return;
  }
  if (req.path == "/ws/live") {
    tcp().expires_never();
    upgraded_ = true;
    std::make_shared<LiveSession>(std::move(accepted_), context_)->Run(std::move(request));
    return;
  }
  Respond(req, ErrorResponse(core::NotFound("no WebSocket at " + req.path)), version, false);
}

void HttpSession::RefuseLater(HttpRequest request, HttpResponse response, unsigned version) {
  refusal_timer_.emplace(executor_);
  refusal_timer_->expires_after(Ms(context_.options.failed_upgrade_delay_ms));
  refusal_timer_->async_wait([self = shared_from_this(), request = std::move(request),
                              response = std::move(response), version](beast::error_code) mutable {
    self->Respond(request, std::move(response), version, false);
  });
}

void HttpSession::Respond(const HttpRequest& request, HttpResponse response, unsigned version,
                          bool keep_alive) {
  auto res = std::make_shared<http::response<http::string_body>>(
      static_cast<http::status>(response.status), version);
  res->set(http::field::server, "station-server");
  res->set(http::field::content_type, response.content_type);
  for (const auto& [name, value] : SecurityHeaders(host_)) res->set(name, value);
  for (const auto& [name, value] : response.headers) res->set(name, value);
  res->keep_alive(keep_alive);
  if (request.method == "HEAD") {
    res->content_length(response.body.size());
  } else {
    res->body() = std::move(response.body);
    res->prepare_payload();
  }
  const bool close = !keep_alive || closing_;
  // Its own deadline: a slow handler before it took none of it.
  tcp().expires_after(Ms(context_.options.write_timeout_ms));
  std::visit(
      [&](auto& stream) {
        http::async_write(
            stream, *res,
            [self = shared_from_this(), res, close](beast::error_code ec, size_t bytes) {
              self->OnWrite(close, ec, bytes);
            });
      },
      accepted_.stream);
}

void HttpSession::OnWrite(bool close, beast::error_code ec, size_t) {
  if (ec) return;
  if (close) return DoShutdown();
  DoRead();
}

void HttpSession::DoShutdown() {
  if (auto* tls = std::get_if<TlsStream>(&accepted_.stream)) {
    // close_notify, bounded by the write deadline; the socket closes with the session.
    tcp().expires_after(Ms(context_.options.write_timeout_ms));
    tls->async_shutdown([self = shared_from_this()](beast::error_code) {});
    return;
  }
  beast::error_code ec;
  tcp().socket().shutdown(tcp::socket::shutdown_send, ec);
}

}  // namespace station::server::net
