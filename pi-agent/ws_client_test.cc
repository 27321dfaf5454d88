// The WebSocket client against a real Beast server on 127.0.0.1:0: token,
// hello, frames, ping/pong clock offset, reconnection, refusal and
// unreachable servers.
#include "pi-agent/ws_client.h"

#include <gtest/gtest.h>
#include <sys/socket.h>

#include <algorithm>
#include <atomic>
#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <future>
#include <limits>
#include <thread>
#include <vector>

#include "core/io/clock.h"

namespace station::agent {
namespace {

namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;

constexpr int64_t kServerClockAheadUs = 5'000'000;
int64_t ServerNow() { return core::SteadyNowUs() + kServerClockAheadUs; }

// A scripted, synchronous server: the script runs on its own thread. On
// teardown the sockets are shut down at the OS level so a blocked script
// always ends (a failing test must not hang).
class ScriptedServer {
 public:
  ScriptedServer() : acceptor_(ioc_, tcp::endpoint(net::ip::make_address("127.0.0.1"), 0)) {
    port_ = acceptor_.local_endpoint().port();
  }
  ~ScriptedServer() {
    ::shutdown(acceptor_.native_handle(), SHUT_RDWR);
    const int fd = socket_fd_.load();
    if (fd >= 0) ::shutdown(fd, SHUT_RDWR);
    if (thread_.joinable()) thread_.join();
  }
  int port() const { return port_; }
  std::string url() const { return "ws://127.0.0.1:" + std::to_string(port_) + "/ws/agent"; }

  void Run(std::function<void(ScriptedServer&)> script) {
    thread_ = std::thread([this, script] {
      try {
        script(*this);
      } catch (const std::exception& e) {
        error_ = e.what();
      }
      done_ = true;
    });
  }
  void Join() {
    if (thread_.joinable()) thread_.join();
  }

  // Accepts one connection and returns its upgrade request.
  http::request<http::string_body> AcceptHttp(tcp::socket* socket) {
    acceptor_.accept(*socket);
    socket_fd_ = socket->native_handle();
    http::request<http::string_body> req;
    http::read(*socket, buffer_, req);
    return req;
  }
  std::string Read(websocket::stream<tcp::socket>& ws) {
    beast::flat_buffer b;
    ws.read(b);
    return beast::buffers_to_string(b.data());
  }

  std::string error_;
  std::atomic<bool> done_{false};

 private:
  net::io_context ioc_;
  tcp::acceptor acceptor_;
  int port_ = 0;
  std::atomic<int> socket_fd_{-1};
  beast::flat_buffer buffer_;
  std::thread thread_;
};

WsClientOptions Options(const std::string& url) {
  WsClientOptions o;
  o.url = url;
  o.token = "secret-token";
  o.hello = core::HelloMessage{"left", 640, 480, 30, "pi-agent/1.0"};
  o.connect_timeout = std::chrono::milliseconds(2000);
  o.initial_backoff = std::chrono::milliseconds(20);
  o.max_backoff = std::chrono::milliseconds(200);
  o.rtt_ping_interval = std::chrono::milliseconds(50);
  return o;
}

struct ConnectionLog {
  std::string authorization, target;
  core::HelloMessage hello;
  bool hello_first = false;
  std::optional<core::PongMessage> pong;
  int64_t ping_sent_server_us = 0;
  int64_t pong_received_server_us = 0;
  std::vector<core::FrameMessage> frames;
  std::vector<int64_t> frame_received_server_us;
};

// Accepts, checks the upgrade, reads hello, pings, and reads until the pong
// and `frames` frames have arrived.
ConnectionLog ServeOne(ScriptedServer& s, int frames) {
  ConnectionLog log;
  net::io_context ioc;
  tcp::socket socket(ioc);
  auto req = s.AcceptHttp(&socket);
  log.authorization = std::string(req[http::field::authorization]);
  log.target = std::string(req.target());
  websocket::stream<tcp::socket> ws(std::move(socket));
  ws.accept(req);
  auto first = core::ParseAgentMessage(s.Read(ws));
  if (first.ok() && std::holds_alternative<core::HelloMessage>(*first)) {
    log.hello_first = true;
    log.hello = std::get<core::HelloMessage>(*first);
  }
  const int64_t ping_us = ServerNow();
  log.ping_sent_server_us = ping_us;
  ws.text(true);
  ws.write(net::buffer(core::Encode(core::PingMessage{ping_us})));
  while (!log.pong || static_cast<int>(log.frames.size()) < frames) {
    auto msg = core::ParseAgentMessage(s.Read(ws));
    const int64_t now = ServerNow();
    if (!msg.ok()) throw std::runtime_error("bad message: " + msg.error().message);
    if (auto* p = std::get_if<core::PongMessage>(&*msg)) {
      log.pong = *p;
      log.pong_received_server_us = now;
    } else if (auto* f = std::get_if<core::FrameMessage>(&*msg)) {
      log.frames.push_back(*f);
      log.frame_received_server_us.push_back(now);
    }
  }
  return log;  // the socket closes abruptly here: a dropped connection
}

TEST(WsClient, HelloFramesPingPongAndReconnect) {
  ScriptedServer server;
  std::promise<std::vector<ConnectionLog>> logs_promise;
  auto logs_future = logs_promise.get_future();
  server.Run([&logs_promise](ScriptedServer& s) {
    std::vector<ConnectionLog> logs;
    logs.push_back(ServeOne(s, 5));
    logs.push_back(ServeOne(s, 3));  // after the drop, the agent must come back
    logs_promise.set_value(std::move(logs));
  });
  WsClient client(Options(server.url()));
  ASSERT_TRUE(client.Start().ok());
  int64_t seq = 0;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  while (logs_future.wait_for(std::chrono::milliseconds(10)) != std::future_status::ready) {
    ASSERT_LT(std::chrono::steady_clock::now(), deadline)
        << "server script did not finish: " << server.error_;
    if (!client.ClockOffsetUs()) continue;  // stamp frames only once the clock is synchronised
    core::FrameMessage f{
        "left", seq++, client.ServerTimeUs(core::SteadyNowUs()), {{1, 100.5, 200.25, 50, {}}}};
    client.SendFrame(core::Encode(f));
  }
  const auto logs = logs_future.get();
  ASSERT_TRUE(server.error_.empty()) << server.error_;
  ASSERT_EQ(logs.size(), 2u);
  // The agent's server clock is off by at most the delay of its best ping,
  // which is at most any ping's round trip: the slack below grows with the
  // round trips seen (~0.2 ms here, tens of ms under qemu's emulation), so a
  // wrong or missing offset (5 s) still fails anywhere.
  int64_t rtt_floor = std::numeric_limits<int64_t>::max();
  for (const auto& log : logs) {
    rtt_floor = std::min(rtt_floor, log.pong_received_server_us - log.ping_sent_server_us);
  }
  const int64_t slack = 2'000 + rtt_floor;
  for (const auto& log : logs) {
    EXPECT_EQ(log.authorization, "Bearer secret-token");
    EXPECT_EQ(log.target, "/ws/agent");
    EXPECT_TRUE(log.hello_first);
    EXPECT_EQ(log.hello.camera, "left");
    EXPECT_EQ(log.hello.width, 640);
    ASSERT_TRUE(log.pong.has_value());
    // agent_us is the ping's arrival on the agent's estimate of server time:
    // between the ping's departure and the pong's arrival (with the slack).
    EXPECT_EQ(log.pong->server_us, log.ping_sent_server_us);
    EXPECT_GE(log.pong->agent_us, log.ping_sent_server_us - slack);
    EXPECT_LE(log.pong->agent_us, log.pong_received_server_us + slack);
    ASSERT_FALSE(log.frames.empty());
    for (size_t i = 0; i < log.frames.size(); ++i) {
      // Capture stamps on the server clock: at or just before arrival.
      const double lag = static_cast<double>(log.frame_received_server_us[i] - log.frames[i].t_us);
      EXPECT_GT(lag, -static_cast<double>(slack));
      EXPECT_LT(lag, 1'000'000.0);  // generous: CI machines stall
      EXPECT_EQ(log.frames[i].markers.size(), 1u);
    }
  }
  EXPECT_LT(logs[0].frames.back().seq, logs[1].frames.front().seq);
  const auto offset = client.ClockOffsetUs();
  ASSERT_TRUE(offset.has_value());
  EXPECT_NEAR(static_cast<double>(*offset), static_cast<double>(kServerClockAheadUs),
              static_cast<double>(3'000 + slack));
  client.Stop(std::chrono::milliseconds(200));
  const auto stats = client.stats();
  EXPECT_GE(stats.connections, 2);
  EXPECT_GE(stats.frames_sent, 8);
  EXPECT_GE(stats.pings, 2);
}

TEST(WsClient, WrongTokenIsReportedAsHttp401) {
  ScriptedServer server;
  server.Run([](ScriptedServer& s) {
    for (int i = 0; i < 2; ++i) {
      net::io_context ioc;
      tcp::socket socket(ioc);
      auto req = s.AcceptHttp(&socket);
      http::response<http::string_body> res{http::status::unauthorized, req.version()};
      res.set(http::field::content_type, "application/json");
      res.body() = R"({"error":"bad agent token"})";
      res.prepare_payload();
      http::write(socket, res);
    }
  });
  WsClientOptions o = Options(server.url());
  o.token = "wrong";
  o.max_retries = 1;
  WsClient client(o);
  ASSERT_TRUE(client.Start().ok());
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(10);
  while (!client.gave_up() && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  EXPECT_TRUE(client.gave_up());
  EXPECT_NE(client.last_error().find("HTTP 401"), std::string::npos) << client.last_error();
  client.Stop();
  server.Join();
}

TEST(WsClient, UnreachableServerGivesUpWithAClearError) {
  int port = 0;
  {
    net::io_context ioc;
    tcp::acceptor a(ioc, tcp::endpoint(net::ip::make_address("127.0.0.1"), 0));
    port = a.local_endpoint().port();
  }  // closed: nothing listens there now
  WsClientOptions o = Options("ws://127.0.0.1:" + std::to_string(port));
  o.max_retries = 2;
  o.max_queued_frames = 10;
  WsClient client(o);
  ASSERT_TRUE(client.Start().ok());
  for (int i = 0; i < 100; ++i) client.SendFrame("{}");
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(10);
  while (!client.gave_up() && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  ASSERT_TRUE(client.gave_up());
  EXPECT_NE(client.last_error().find("cannot connect"), std::string::npos) << client.last_error();
  EXPECT_NE(client.last_error().find("127.0.0.1:" + std::to_string(port)), std::string::npos);
  const auto stats = client.stats();
  EXPECT_EQ(stats.failed_attempts, 3);
  EXPECT_EQ(stats.frames_dropped, 90);  // the queue kept only the newest 10
  EXPECT_EQ(stats.frames_sent, 0);
  client.Stop();
}

TEST(WsClient, HandsStillRequestsToItsHandler) {
  ScriptedServer server;
  server.Run([](ScriptedServer& s) {
    net::io_context ioc;
    tcp::socket socket(ioc);
    auto req = s.AcceptHttp(&socket);
    websocket::stream<tcp::socket> ws(std::move(socket));
    ws.accept(req);
    s.Read(ws);  // hello
    ws.text(true);
    ws.write(net::buffer(std::string(
        R"({"type":"still","capture":"board-1","upload":"/api/captures/board-1/stills/left"})")));
    beast::flat_buffer b;
    beast::error_code ec;
    while (!ec) {  // until the client closes
      ws.read(b, ec);
      b.consume(b.size());
    }
  });
  std::promise<core::StillRequestMessage> got;
  auto future = got.get_future();
  WsClient client(Options(server.url()), {},
                  [&got](const core::StillRequestMessage& m) { got.set_value(m); });
  ASSERT_TRUE(client.Start().ok());
  ASSERT_EQ(future.wait_for(std::chrono::seconds(10)), std::future_status::ready) << server.error_;
  const auto m = future.get();
  EXPECT_EQ(m.capture, "board-1");
  EXPECT_EQ(m.upload, "/api/captures/board-1/stills/left");
  client.Stop(std::chrono::milliseconds(0));
  server.Join();
  EXPECT_TRUE(server.error_.empty()) << server.error_;
}

TEST(HttpPost, SendsTheBodyWithTheTokenAndReadsTheAnswer) {
  ScriptedServer server;
  std::promise<http::request<http::string_body>> seen;
  auto seen_future = seen.get_future();
  server.Run([&seen](ScriptedServer& s) {
    net::io_context ioc;
    tcp::socket socket(ioc);
    auto req = s.AcceptHttp(&socket);
    http::response<http::string_body> res{http::status::created, 11};
    res.set(http::field::content_type, "application/json");
    res.body() = R"({"still":"left-0001.png"})";
    res.prepare_payload();
    http::write(socket, res);
    seen.set_value(std::move(req));
  });
  const std::string body("\x89PNG\r\n\x1a\n\0binary", 15);
  auto url = ParseWsUrl(server.url());
  ASSERT_TRUE(url.ok());
  auto r = HttpPost(*url, "secret-token", "/api/captures/b/stills/left", "image/png", body,
                    std::chrono::milliseconds(5000));
  ASSERT_TRUE(r.ok()) << r.error().message;
  EXPECT_EQ(r->status, 201);
  EXPECT_EQ(r->body, R"({"still":"left-0001.png"})");
  const auto req = seen_future.get();
  EXPECT_EQ(req.method(), http::verb::post);
  EXPECT_EQ(req.target(), "/api/captures/b/stills/left");
  EXPECT_EQ(req[http::field::authorization], "Bearer secret-token");
  EXPECT_EQ(req[http::field::content_type], "image/png");
  EXPECT_EQ(req.body(), body);
  server.Join();

  // Nothing listens on port 1: a one-line error naming the address.
  auto refused = HttpPost(WsUrl{"127.0.0.1", "1", "/"}, "", "/api/x", "image/png", body,
                          std::chrono::milliseconds(1000));
  ASSERT_FALSE(refused.ok());
  EXPECT_NE(refused.error().message.find("http://127.0.0.1:1/api/x: cannot connect"),
            std::string::npos)
      << refused.error().message;
}

TEST(ParseWsUrl, AcceptsAndRejects) {
  auto a = ParseWsUrl("ws://10.0.0.2:8080");
  ASSERT_TRUE(a.ok());
  EXPECT_EQ(a->host, "10.0.0.2");
  EXPECT_EQ(a->port, "8080");
  EXPECT_EQ(a->target, "/ws/agent");
  auto b = ParseWsUrl("ws://station.local:9000/ws/agent?token=abc");
  ASSERT_TRUE(b.ok());
  EXPECT_EQ(b->target, "/ws/agent?token=abc");
  auto c = ParseWsUrl("ws://[::1]:81/x");
  ASSERT_TRUE(c.ok());
  EXPECT_EQ(c->host, "::1");
  EXPECT_EQ(ParseWsUrl("ws://host").value().port, "80");
  EXPECT_FALSE(ParseWsUrl("http://host:80").ok());
  auto secure = ParseWsUrl("wss://host");
  ASSERT_TRUE(secure.ok());
  EXPECT_TRUE(secure->tls);
  EXPECT_EQ(secure->port, "443");
  EXPECT_FALSE(ParseWsUrl("ws://host:80")->tls);
  EXPECT_FALSE(ParseWsUrl("ws://:80").ok());
  EXPECT_FALSE(ParseWsUrl("ws://host:99999").ok());
  EXPECT_FALSE(ParseWsUrl("ws://host:12ab").ok());
}

}  // namespace
}  // namespace station::agent
