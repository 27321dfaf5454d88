// Boost.Beast implementation of the agent's WebSocket client: one io_context
// on one thread, so handlers never run concurrently and need no strand.
#include "pi-agent/ws_client.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <boost/asio/connect.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <charconv>
#include <variant>

#include "core/io/clock.h"
#include "pi-agent/tls_client.h"

namespace station::agent {
namespace {

namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;
using TlsStream = beast::ssl_stream<beast::tcp_stream>;

}  // namespace

std::string WsUrl::Text() const {
  return std::string(tls ? "wss://" : "ws://") + host + ":" + port + target;
}

core::Result<WsUrl> ParseWsUrl(const std::string& url) {
  const bool tls = url.rfind("wss://", 0) == 0;
  if (!tls && url.rfind("ws://", 0) != 0)
    return core::Fail("server '" + url + "': expected ws://HOST:PORT[/PATH] or wss://...");
  const std::string rest = url.substr(tls ? 6 : 5);
  const size_t slash = rest.find_first_of("/?");
  const std::string authority = rest.substr(0, slash);
  std::string target = slash == std::string::npos ? "" : rest.substr(slash);
  if (target.empty() || target[0] == '?') target = "/ws/agent" + target;
  WsUrl out;
  out.target = target;
  out.tls = tls;
  if (!authority.empty() && authority[0] == '[') {  // [IPv6]:port
    const size_t close = authority.find(']');
    if (close == std::string::npos)
      return core::Fail("server '" + url + "': unterminated IPv6 address");
    out.host = authority.substr(1, close - 1);
    if (close + 1 < authority.size() && authority[close + 1] == ':')
      out.port = authority.substr(close + 2);
  } else {
    const size_t colon = authority.rfind(':');
    out.host = authority.substr(0, colon);
    if (colon != std::string::npos) out.port = authority.substr(colon + 1);
  }
  if (out.host.empty()) return core::Fail("server '" + url + "': missing host");
  if (out.port.empty()) out.port = tls ? "443" : "80";
  int port = 0;
  const auto [end, ec] = std::from_chars(out.port.data(), out.port.data() + out.port.size(), port);
  if (ec != std::errc() || end != out.port.data() + out.port.size() || port < 1 || port > 65535) {
    return core::Fail("server '" + url + "': port must be 1..65535");
  }
  return out;
}

core::Status WsClientOptions::Validate() const {
  auto parsed = ParseWsUrl(url);
  if (!parsed.ok()) return parsed.error();
  STATION_RETURN_IF_ERROR(tls.Validate());
  if (!parsed->tls && (!tls.ca_file.empty() || !tls.pin_sha256.empty()))
    return core::Fail("--ca/--pin check a TLS server: use --server wss://...");
  if (max_queued_frames == 0) return core::Fail("ws client: max_queued_frames must be >= 1");
  if (connect_timeout.count() <= 0) return core::Fail("ws client: connect timeout must be > 0");
  if (initial_backoff.count() <= 0 || max_backoff < initial_backoff) {
    return core::Fail("ws client: need 0 < initial backoff <= max backoff");
  }
  if (hello.camera.empty()) return core::Fail("ws client: hello needs a camera name");
  return core::OkStatus();
}

namespace {

// One request and its answer on a connected (and, for TLS, shaken) stream.
template <class Stream>
void WriteAndRead(Stream& stream, http::request<http::string_body>& req, beast::flat_buffer& buffer,
                  http::response<http::string_body>& res, std::chrono::milliseconds timeout,
                  std::string& stage, beast::error_code& failure) {
  stage = "cannot send the request";
  beast::get_lowest_layer(stream).expires_after(timeout);
  http::async_write(stream, req, [&, timeout](beast::error_code ec, std::size_t) {
    if (ec) return void(failure = ec);
    stage = "no answer";
    beast::get_lowest_layer(stream).expires_after(timeout);
    http::async_read(stream, buffer, res, [&](beast::error_code ec2, std::size_t) {
      if (ec2) failure = ec2;
    });
  });
}

}  // namespace

core::Result<HttpPostResult> HttpPost(const WsUrl& server, const std::string& token,
                                      const std::string& target, const std::string& content_type,
                                      const std::string& body, std::chrono::milliseconds timeout,
                                      const TlsVerify& tls) {
  // Asynchronous operations on a private io_context: the stream's timeout
  // applies to each (Beast's synchronous calls have none).
  net::io_context ioc;
  tcp::resolver resolver(ioc);
  std::shared_ptr<net::ssl::context> tls_context;
  if (server.tls) {
    auto made = MakeClientTlsContext(tls);
    if (!made.ok()) return made.error();
    tls_context = std::move(made).value();
  }
  std::variant<beast::tcp_stream, TlsStream> stream =
      tls_context
          ? std::variant<beast::tcp_stream, TlsStream>(std::in_place_type<TlsStream>, ioc,
                                                       *tls_context)
          : std::variant<beast::tcp_stream, TlsStream>(std::in_place_type<beast::tcp_stream>, ioc);
  beast::tcp_stream& tcp_stream =
      std::visit([](auto& s) -> beast::tcp_stream& { return beast::get_lowest_layer(s); }, stream);
  auto check = std::make_shared<TlsCheck>();
  if (auto* secure = std::get_if<TlsStream>(&stream))
    STATION_RETURN_IF_ERROR(PrepareTlsStream(*secure, server.host, tls, check));
  http::request<http::string_body> req{http::verb::post, target, 11};
  req.set(http::field::host, server.host + ":" + server.port);
  req.set(http::field::user_agent, "pi-agent/1.0");
  req.set(http::field::content_type, content_type);
  if (!token.empty()) req.set(http::field::authorization, "Bearer " + token);
  req.keep_alive(false);
  req.body() = body;
  req.prepare_payload();
  beast::flat_buffer buffer;
  http::response<http::string_body> res;
  beast::error_code failure;
  std::string stage = "cannot resolve " + server.host;
  auto exchange = [&] {
    std::visit([&](auto& s) { WriteAndRead(s, req, buffer, res, timeout, stage, failure); },
               stream);
  };
  resolver.async_resolve(server.host, server.port, [&](beast::error_code ec, auto results) {
    if (ec) return void(failure = ec);
    stage = "cannot connect";
    tcp_stream.expires_after(timeout);
    tcp_stream.async_connect(results, [&](beast::error_code ec2, const tcp::endpoint&) {
      if (ec2) return void(failure = ec2);
      auto* secure = std::get_if<TlsStream>(&stream);
      if (!secure) return exchange();
      stage = "TLS";
      secure->async_handshake(net::ssl::stream_base::client, [&](beast::error_code ec3) {
        if (ec3) return void(failure = ec3);
        exchange();
      });
    });
  });
  ioc.run();
  beast::error_code ignored;
  tcp_stream.socket().shutdown(tcp::socket::shutdown_both, ignored);
  const std::string where =
      std::string(server.tls ? "https://" : "http://") + server.host + ":" + server.port + target;
  if (failure && stage == "TLS")
    return core::Fail(where + ": " + DescribeTlsFailure(failure, tls, *check));
  if (failure) return core::Fail(where + ": " + stage + ": " + failure.message());
  return HttpPostResult{static_cast<int>(res.result_int()), res.body()};
}

using PlainWs = websocket::stream<beast::tcp_stream>;
using TlsWs = websocket::stream<TlsStream>;

// One connection attempt: the WebSocket over TCP or TLS.
struct Connection {
  Connection(net::io_context& ioc, net::ssl::context* tls)
      : ws(tls ? std::variant<PlainWs, TlsWs>(std::in_place_type<TlsWs>, ioc, *tls)
               : std::variant<PlainWs, TlsWs>(std::in_place_type<PlainWs>, ioc)) {}
  template <class F>
  decltype(auto) Visit(F&& f) {
    return std::visit(std::forward<F>(f), ws);
  }
  beast::tcp_stream& tcp() {
    return Visit([](auto& w) -> beast::tcp_stream& { return beast::get_lowest_layer(w); });
  }

  std::variant<PlainWs, TlsWs> ws;
  beast::flat_buffer buffer;
  websocket::response_type response;
  std::shared_ptr<TlsCheck> check = std::make_shared<TlsCheck>();
};

struct WsClient::Impl {
  Impl(WsClientOptions o, ConfigHandler h, StillHandler s, std::atomic<bool>* gave_up_flag)
      : options(std::move(o)),
        on_config(std::move(h)),
        on_still(std::move(s)),
        gave_up(gave_up_flag),
        work(net::make_work_guard(ioc)),
        resolver(ioc),
        retry_timer(ioc),
        ping_timer(ioc),
        backoff(options.initial_backoff) {}

  WsClientOptions options;
  ConfigHandler on_config;
  StillHandler on_still;
  std::atomic<bool>* gave_up;
  WsUrl url;
  std::shared_ptr<net::ssl::context> tls_context;  // wss:// only
  net::io_context ioc;
  net::executor_work_guard<net::io_context::executor_type> work;
  tcp::resolver resolver;
  net::steady_timer retry_timer, ping_timer;
  std::thread thread;

  // Network-thread state.
  std::shared_ptr<Connection> conn;
  bool writing = false, closing = false, close_after_write = false, ping_due = false,
       offset_stale = false;
  std::deque<std::string> control;  // hello and pongs go before frames
  std::chrono::milliseconds backoff;
  int failures = 0;
  int64_t ping_sent_us = 0;

  // Shared with the capture thread.
  mutable std::mutex mu;
  std::deque<std::string> frames;
  std::optional<std::string> preview;
  WsClientStats stats;
  ClockOffsetEstimator clock;
  std::string last_error;
  std::atomic<bool> busy{false};  // a write is in flight

  // Resolve, TCP connect, then the WebSocket handshake; each stage's handler
  // drops out when a newer connection has replaced `c`.
  void Connect() {
    auto c = std::make_shared<Connection>(ioc, tls_context.get());
    conn = c;
    resolver.async_resolve(
        url.host, url.port, [this, c](beast::error_code ec, tcp::resolver::results_type results) {
          if (c != conn) return;
          if (ec) return Fail(c, "cannot resolve " + url.host, ec);
          c->tcp().expires_after(options.connect_timeout);
          c->tcp().async_connect(results, [this, c](beast::error_code ec2, const tcp::endpoint&) {
            if (c != conn) return;
            if (ec2) return Fail(c, "cannot connect", ec2);
            SecureThenHandshake(c);
          });
        });
  }

  // wss://: the TLS handshake (within the same connect timeout), verified
  // as options.tls says, before the WebSocket's.
  void SecureThenHandshake(const std::shared_ptr<Connection>& c) {
    auto* tls = std::get_if<TlsWs>(&c->ws);
    if (!tls) return Handshake(c);
    auto prepared = PrepareTlsStream(tls->next_layer(), url.host, options.tls, c->check);
    if (!prepared.ok()) return FailWith(c, prepared.error().message);
    tls->next_layer().async_handshake(
        net::ssl::stream_base::client, [this, c](beast::error_code ec) {
          if (c != conn) return;
          if (ec) {
            return FailWith(c, DescribeTlsFailure(ec, options.tls, *c->check));
          }
          Handshake(c);
        });
  }

  void Handshake(const std::shared_ptr<Connection>& c) {
    // Frames are small and time-critical, and a Nagle-delayed ping
    // (40 ms behind a delayed ACK) would bias the clock offset by half.
    beast::error_code nodelay_ec;
    c->tcp().socket().set_option(tcp::no_delay(true), nodelay_ec);
    const std::string token = options.token;
    c->Visit([&](auto& ws) {
      ws.set_option(websocket::stream_base::decorator([token](websocket::request_type& req) {
        req.set(http::field::user_agent, "pi-agent/1.0");
        if (!token.empty()) req.set(http::field::authorization, "Bearer " + token);
      }));
      ws.control_callback([this](websocket::frame_type kind, beast::string_view payload) {
        if (kind == websocket::frame_type::pong) OnPong(payload);
      });
      ws.async_handshake(c->response, url.host + ":" + url.port, url.target,
                         [this, c](beast::error_code ec) {
                           if (c != conn) return;
                           if (ec) return FailHandshake(c, ec);
                           OnConnected(c);
                         });
    });
  }

  // A pong carrying our last RTT ping's send time closes a round trip.
  void OnPong(beast::string_view payload) {
    int64_t sent = 0;
    const auto [end, err] = std::from_chars(payload.data(), payload.data() + payload.size(), sent);
    if (err != std::errc() || sent != ping_sent_us) return;
    std::lock_guard<std::mutex> lock(mu);
    clock.AddRoundTrip(core::SteadyNowUs() - sent);
  }

  void FailHandshake(const std::shared_ptr<Connection>& c, beast::error_code ec) {
    if (ec == websocket::error::upgrade_declined) {
      const unsigned status = c->response.result_int();
      return Fail(c,
                  "server refused the WebSocket upgrade with HTTP " + std::to_string(status) +
                      (status == 401   ? " (wrong or missing agent token)"
                       : status == 403 ? " (the server does not take this host name: its "
                                         "--allow-host)"
                                       : ""),
                  ec);
    }
    Fail(c, "WebSocket handshake failed", ec);
  }

  void OnConnected(const std::shared_ptr<Connection>& c) {
    c->tcp().expires_never();
    websocket::stream_base::timeout timeouts{};
    timeouts.handshake_timeout = options.connect_timeout;
    timeouts.idle_timeout = options.idle_timeout;
    timeouts.keep_alive_pings = true;
    c->Visit([&](auto& ws) {
      ws.set_option(timeouts);
      ws.text(true);
      ws.read_message_max(1 << 20);
    });
    failures = 0;
    backoff = options.initial_backoff;
    offset_stale = true;  // the server may have restarted with another clock
    {
      std::lock_guard<std::mutex> lock(mu);
      ++stats.connections;
      stats.connected = true;
    }
    spdlog::info("connected to {} as camera '{}'", url.Text(), options.hello.camera);
    control.clear();
    control.push_back(core::Encode(options.hello));
    if (options.after_hello) {
      if (std::string next = options.after_hello(); !next.empty()) control.push_back(next);
    }
    DoRead(c);
    SchedulePing(c);
    DoWrite();
  }

  void DoRead(const std::shared_ptr<Connection>& c) {
    c->Visit([&](auto& ws) {
      ws.async_read(c->buffer, [this, c](beast::error_code ec, std::size_t) {
        const int64_t received_us = core::SteadyNowUs();
        if (c != conn) return;
        if (ec) return Fail(c, "connection lost", ec);
        const std::string text = beast::buffers_to_string(c->buffer.data());
        c->buffer.consume(c->buffer.size());
        Handle(text, received_us);
        DoRead(c);
      });
    });
  }

  void Handle(const std::string& text, int64_t received_us) {
    auto msg = core::ParseServerToAgentMessage(text);
    if (!msg.ok()) {
      spdlog::warn("ignoring a server message: {}", msg.error().message);
      return;
    }
    if (const auto* ping = std::get_if<core::PingMessage>(&*msg)) {
      int64_t agent_us = 0;
      {
        std::lock_guard<std::mutex> lock(mu);
        if (offset_stale) clock.Reset();
        offset_stale = false;
        clock.AddPing(ping->server_us, received_us);
        ++stats.pings;
        agent_us = received_us + *clock.OffsetUs();
      }
      // agent_us: the ping's arrival on the clock the agent stamps frames
      // with (server time as the agent estimates it).
      control.push_back(core::Encode(core::PongMessage{ping->server_us, agent_us}));
      DoWrite();
    } else if (const auto* config = std::get_if<core::ConfigMessage>(&*msg)) {
      {
        std::lock_guard<std::mutex> lock(mu);
        ++stats.configs;
      }
      if (on_config) {
        try {
          if (std::string answer = on_config(*config); !answer.empty()) {
            control.push_back(std::move(answer));
            DoWrite();
          }
        } catch (const std::exception& e) {
          spdlog::error("config message handler failed: {}", e.what());
        }
      }
    } else if (const auto* still = std::get_if<core::StillRequestMessage>(&*msg)) {
      if (!on_still) {
        spdlog::warn("ignoring a still request: this agent does not upload stills");
        return;
      }
      try {
        on_still(*still);
      } catch (const std::exception& e) {
        spdlog::error("still request handler failed: {}", e.what());
      }
    } else if (const auto* error = std::get_if<core::ErrorMessage>(&*msg)) {
      spdlog::warn("server reports: {}", error->message);
    }
  }

  void SchedulePing(const std::shared_ptr<Connection>& c) {
    if (options.rtt_ping_interval.count() <= 0) return;
    ping_timer.expires_after(options.rtt_ping_interval);
    ping_timer.async_wait([this, c](beast::error_code ec) {
      if (ec || c != conn) return;
      ping_due = true;
      DoWrite();
      SchedulePing(c);
    });
  }

  // Starts the next write: a due RTT ping, then control messages, frames,
  // the preview. One write is in flight at a time (Beast's rule).
  void DoWrite() {
    const std::shared_ptr<Connection> c = conn;
    if (!c || writing || !IsConnected()) return;
    if (closing) {
      if (close_after_write) DoClose();
      return;
    }
    if (ping_due) return WritePing(c);
    bool is_frame = false;
    std::shared_ptr<std::string> message = NextMessage(&is_frame);
    if (message) WriteMessage(c, std::move(message), is_frame);
  }

  // An RTT ping carrying its send time; the pong's payload returns it.
  void WritePing(const std::shared_ptr<Connection>& c) {
    ping_due = false;
    ping_sent_us = core::SteadyNowUs();
    writing = true;
    busy = true;
    c->Visit([&](auto& ws) {
      ws.async_ping(websocket::ping_data(std::to_string(ping_sent_us)),
                    [this, c](beast::error_code ec) {
                      if (c != conn) return;
                      writing = false;
                      busy = false;
                      if (ec) return Fail(c, "connection lost", ec);
                      DoWrite();
                    });
    });
  }

  // The next queued message in priority order, or null when none is queued.
  std::shared_ptr<std::string> NextMessage(bool* is_frame) {
    auto message = std::make_shared<std::string>();
    if (!control.empty()) {
      *message = std::move(control.front());
      control.pop_front();
      return message;
    }
    std::lock_guard<std::mutex> lock(mu);
    if (!frames.empty()) {
      *message = std::move(frames.front());
      frames.pop_front();
      *is_frame = true;
    } else if (preview) {
      *message = std::move(*preview);
      preview.reset();
    } else {
      return nullptr;
    }
    return message;
  }

  void WriteMessage(const std::shared_ptr<Connection>& c, std::shared_ptr<std::string> message,
                    bool is_frame) {
    writing = true;
    busy = true;
    c->Visit([&](auto& ws) {
      ws.async_write(net::buffer(*message),
                     [this, c, message, is_frame](beast::error_code ec, std::size_t) {
                       if (c != conn) return;
                       writing = false;
                       busy = false;
                       if (is_frame) {
                         std::lock_guard<std::mutex> lock(mu);
                         ++(ec ? stats.frames_dropped : stats.frames_sent);
                       }
                       if (ec) return Fail(c, "connection lost", ec);
                       if (closing) return DoClose();
                       DoWrite();
                     });
    });
  }

  bool IsConnected() const {
    std::lock_guard<std::mutex> lock(mu);
    return stats.connected;
  }

  void Fail(const std::shared_ptr<Connection>& c, const std::string& what, beast::error_code ec) {
    FailWith(c, what + ": " + ec.message());
  }

  // The attempt or link `c` ended for `reason`: retry with backoff, or give up.
  void FailWith(const std::shared_ptr<Connection>& c, const std::string& reason) {
    if (c != conn) return;
    const bool was_connected = IsConnected();
    conn.reset();
    writing = false;
    busy = false;
    ping_timer.cancel();
    beast::error_code ignored;
    c->tcp().socket().close(ignored);
    const std::string where = url.Text();
    {
      std::lock_guard<std::mutex> lock(mu);
      stats.connected = false;
      last_error = where + ": " + reason;
      if (!was_connected) ++stats.failed_attempts;
    }
    if (closing) return Finish();
    if (was_connected) {
      spdlog::warn("{}: {}; reconnecting", where, reason);
      backoff = options.initial_backoff;
    } else {
      ++failures;
      if (options.max_retries >= 0 && failures > options.max_retries) {
        spdlog::error("{}: {}; giving up after {} attempts", where, reason, failures);
        gave_up->store(true);
        return Finish();
      }
      spdlog::warn("{}: {} (attempt {}); retrying in {} ms", where, reason, failures,
                   backoff.count());
    }
    retry_timer.expires_after(backoff);
    backoff = std::min(backoff * 2, options.max_backoff);
    retry_timer.async_wait([this](beast::error_code tec) {
      if (tec || closing) return;
      Connect();
    });
  }

  void RequestClose() {
    closing = true;
    retry_timer.cancel();
    ping_timer.cancel();
    if (!conn || !IsConnected()) return Finish();
    if (writing) {
      close_after_write = true;
      return;
    }
    DoClose();
  }

  void DoClose() {
    const std::shared_ptr<Connection> c = conn;
    if (!c) return Finish();
    writing = true;
    c->Visit([&](auto& ws) {
      ws.async_close(websocket::close_code::normal, [this, c](beast::error_code) {
        if (c != conn) return;
        Finish();
      });
    });
  }

  void Finish() {
    if (conn) {
      beast::error_code ignored;
      conn->tcp().socket().close(ignored);
      conn.reset();
    }
    {
      std::lock_guard<std::mutex> lock(mu);
      stats.connected = false;
    }
    retry_timer.cancel();
    ping_timer.cancel();
    resolver.cancel();
    work.reset();
  }
};

WsClient::WsClient(WsClientOptions options, ConfigHandler on_config, StillHandler on_still)
    : impl_(std::make_unique<Impl>(std::move(options), std::move(on_config), std::move(on_still),
                                   &gave_up_)) {}

WsClient::~WsClient() { Stop(std::chrono::milliseconds(0)); }

core::Status WsClient::Start() {
  STATION_RETURN_IF_ERROR(impl_->options.Validate());
  auto url = ParseWsUrl(impl_->options.url);
  impl_->url = *url;
  if (url->tls && !impl_->tls_context) {
    auto context = MakeClientTlsContext(impl_->options.tls);
    if (!context.ok()) return context.error();
    impl_->tls_context = std::move(context).value();
  }
  if (impl_->thread.joinable()) return core::Fail("ws client: already started");
  net::post(impl_->ioc, [impl = impl_.get()] { impl->Connect(); });
  impl_->thread = std::thread([impl = impl_.get()] {
    try {
      impl->ioc.run();
    } catch (const std::exception& e) {
      spdlog::error("network thread stopped: {}", e.what());
    }
  });
  return core::OkStatus();
}

void WsClient::SendFrame(std::string message) {
  {
    std::lock_guard<std::mutex> lock(impl_->mu);
    if (impl_->frames.size() >= impl_->options.max_queued_frames) {
      impl_->frames.pop_front();
      ++impl_->stats.frames_dropped;
    }
    impl_->frames.push_back(std::move(message));
  }
  net::post(impl_->ioc, [impl = impl_.get()] { impl->DoWrite(); });
}

void WsClient::SendPreview(std::string message) {
  {
    std::lock_guard<std::mutex> lock(impl_->mu);
    impl_->preview = std::move(message);
  }
  net::post(impl_->ioc, [impl = impl_.get()] { impl->DoWrite(); });
}

int64_t WsClient::ServerTimeUs(int64_t local_monotonic_us) const {
  std::lock_guard<std::mutex> lock(impl_->mu);
  const auto offset = impl_->clock.OffsetUs();
  return local_monotonic_us + (offset ? *offset : core::SystemNowUs() - core::SteadyNowUs());
}

std::optional<int64_t> WsClient::ClockOffsetUs() const {
  std::lock_guard<std::mutex> lock(impl_->mu);
  return impl_->clock.OffsetUs();
}

std::string WsClient::last_error() const {
  std::lock_guard<std::mutex> lock(impl_->mu);
  return impl_->last_error;
}

WsClientStats WsClient::stats() const {
  std::lock_guard<std::mutex> lock(impl_->mu);
  return impl_->stats;
}

void WsClient::Stop(std::chrono::milliseconds drain) {
  if (!impl_->thread.joinable()) return;
  // Let the network thread send what is queued while the link is up.
  const auto deadline = std::chrono::steady_clock::now() + drain;
  while (std::chrono::steady_clock::now() < deadline) {
    bool pending = false;
    {
      std::lock_guard<std::mutex> lock(impl_->mu);
      if (!impl_->stats.connected) break;
      pending = !impl_->frames.empty() || impl_->preview.has_value();
    }
    if (!pending && !impl_->busy) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  net::post(impl_->ioc, [impl = impl_.get()] { impl->RequestClose(); });
  // The close handshake is bounded by the stream's handshake timeout; stop
  // the loop outright if the server never answers.
  const auto hard_deadline =
      std::chrono::steady_clock::now() + impl_->options.connect_timeout + std::chrono::seconds(1);
  while (!impl_->ioc.stopped() && std::chrono::steady_clock::now() < hard_deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  impl_->ioc.stop();
  impl_->thread.join();
}

}  // namespace station::agent
