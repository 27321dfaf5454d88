// Socket-level tests of the server's transport (issue 15) with raw Asio
// sockets on loopback: header and body limits, slow-loris, a connection
// flood, the Origin rule and Host allow-list, security headers, the delayed
// answer to a wrong agent token, the write deadline and accept back-off.
#include <gtest/gtest.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <boost/asio/connect.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/read.hpp>
#include <boost/asio/write.hpp>
#include <chrono>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "core/rigid_fit.h"
#include "server/station_server.h"

namespace station {
namespace {

using namespace std::chrono_literals;
namespace asio = boost::asio;
using tcp = asio::ip::tcp;
using Clock = std::chrono::steady_clock;

constexpr char kToken[] = "transport-test-token-0123";

server::StationServerOptions FastOptions() {
  server::StationServerOptions o;
  o.port = 0;
  o.agent_token = kToken;
  o.read_timeout_ms = 300;
  o.failed_upgrade_delay_ms = 600;
  return o;
}

// A station with no cameras (set-up mode) and three test routes.
struct Station {
  explicit Station(server::StationServerOptions options = FastOptions()) {
    srv =
        std::make_unique<server::StationServer>(core::Calibration{}, core::ThesisProbe(), options);
    srv->router().Add("POST", "/echo", [](const server::net::HttpRequest& r) {
      return server::net::JsonResponse({{"bytes", r.body.size()}});
    });
    srv->router().Add("POST", "/upload", [](const server::net::HttpRequest& r) {
      return server::net::JsonResponse({{"bytes", r.body.size()}});
    });
    srv->AllowLargeBodies("/upload", 256 * 1024);
    // Slower than the read deadline: the answer must still go out.
    srv->router().Add("GET", "/slow",
                      [](const server::net::HttpRequest&) {
                        std::this_thread::sleep_for(700ms);
                        return server::net::JsonResponse({{"slow", true}});
                      },
                      {.blocking = true});
    auto status = srv->Start();
    EXPECT_TRUE(status.ok()) << status.error().message;
  }
  uint16_t port() const { return srv->port(); }
  std::string host() const { return "127.0.0.1:" + std::to_string(port()); }
  std::unique_ptr<server::StationServer> srv;
};

// A blocking client socket (the server's deadlines end every read here).
struct Raw {
  explicit Raw(uint16_t port) {
    boost::system::error_code ec;
    socket.connect({asio::ip::make_address("127.0.0.1"), port}, ec);
    connected = !ec;
  }
  // Whether the server closed it, without waiting.
  bool ClosedByServer() {
    char byte;
    return ::recv(socket.native_handle(), &byte, 1, MSG_PEEK | MSG_DONTWAIT) == 0;
  }
  bool Write(const std::string& data) {
    boost::system::error_code ec;
    asio::write(socket, asio::buffer(data), ec);
    return !ec;
  }
  // Everything until the server closes, or what came before the timeout.
  std::string ReadAll(bool* closed = nullptr) {
    std::string out;
    char buf[4096];
    for (;;) {
      boost::system::error_code ec;
      const size_t n = socket.read_some(asio::buffer(buf), ec);
      out.append(buf, n);
      if (ec) {
        if (closed) *closed = ec == asio::error::eof || ec == asio::error::connection_reset;
        return out;
      }
    }
  }
  asio::io_context ioc;
  tcp::socket socket{ioc};
  bool connected = false;
};

int StatusOf(const std::string& response) {
  if (response.rfind("HTTP/1.1 ", 0) != 0) return 0;
  return std::stoi(response.substr(9, 3));
}

std::string Request(const std::string& method, const std::string& target, const std::string& host,
                    const std::string& extra = "", const std::string& body = "") {
  return method + " " + target + " HTTP/1.1\r\nHost: " + host + "\r\nConnection: close\r\n" +
         extra + (body.empty() ? "" : "Content-Length: " + std::to_string(body.size()) + "\r\n") +
         "\r\n" + body;
}

std::string Exchange(uint16_t port, const std::string& request) {
  Raw raw(port);
  EXPECT_TRUE(raw.connected);
  raw.Write(request);
  return raw.ReadAll();
}

std::string Upgrade(const std::string& path, const std::string& host, const std::string& extra) {
  return "GET " + path + " HTTP/1.1\r\nHost: " + host +
         "\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
         "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n" +
         extra + "\r\n";
}

// Reads an upgrade's answer up to the end of its header.
int UpgradeStatus(uint16_t port, const std::string& request) {
  Raw raw(port);
  raw.Write(request);
  std::string got;
  char buf[1024];
  while (got.find("\r\n\r\n") == std::string::npos) {
    boost::system::error_code ec;
    const size_t n = raw.socket.read_some(asio::buffer(buf), ec);
    got.append(buf, n);
    if (ec) break;
  }
  return StatusOf(got);
}

TEST(Transport, AHeaderOverTheLimitIs413) {
  Station st;
  const std::string pad = "X-Pad: " + std::string(20 * 1024, 'a') + "\r\n";
  EXPECT_EQ(StatusOf(Exchange(st.port(), Request("GET", "/api/health", st.host(), pad))), 413);
}

TEST(Transport, BodiesOver64KiBAre413ExceptOnUploadPaths) {
  Station st;
  const std::string body(70 * 1024, 'x');
  EXPECT_EQ(StatusOf(Exchange(st.port(), Request("POST", "/echo", st.host(), "", body))), 413);
  EXPECT_EQ(StatusOf(Exchange(st.port(), Request("POST", "/echo", st.host(), "", "{}"))), 200);
  const std::string reply = Exchange(st.port(), Request("POST", "/upload", st.host(), "", body));
  EXPECT_EQ(StatusOf(reply), 200);
  EXPECT_NE(reply.find("\"bytes\":71680"), std::string::npos) << reply;
}

TEST(Transport, SlowLorisIsCutAtTheReadDeadline) {
  Station st;  // 300 ms for a request's header and body
  Raw raw(st.port());
  ASSERT_TRUE(raw.Write("GET /api/health HTTP/1.1\r\nHost: " + st.host() + "\r\n"));
  std::atomic<bool> stop{false};
  // One header byte every 50 ms: each read makes progress, none completes.
  std::thread trickle([&] {
    while (!stop && raw.Write("X")) std::this_thread::sleep_for(50ms);
  });
  const auto start = Clock::now();
  bool closed = false;
  raw.ReadAll(&closed);
  const auto took = Clock::now() - start;
  stop = true;
  trickle.join();
  EXPECT_TRUE(closed);
  EXPECT_LT(took, 2s);  // 300 ms and scheduling; the trickle alone would go on
}

TEST(Transport, AConnectionFloodIsCappedPerAddress) {
  auto options = FastOptions();
  options.max_connections_per_address = 4;
  options.read_timeout_ms = 5000;
  Station st(options);
  std::vector<std::unique_ptr<Raw>> flood;
  for (int i = 0; i < 10; ++i) flood.push_back(std::make_unique<Raw>(st.port()));
  std::this_thread::sleep_for(300ms);  // accepted, and the refused ones closed
  int closed_at_once = 0;
  for (auto& raw : flood) closed_at_once += raw->ClosedByServer() ? 1 : 0;
  EXPECT_EQ(closed_at_once, 6);
  EXPECT_EQ(st.srv->metrics().connections_refused.load(), 6);
  flood.clear();  // their slots come back
  std::this_thread::sleep_for(100ms);
  EXPECT_EQ(StatusOf(Exchange(st.port(), Request("GET", "/api/health", st.host()))), 200);
}

TEST(Transport, WebSocketsRefuseAForeignOriginBeforeTheUpgrade) {
  Station st;
  const std::string bearer = std::string("Authorization: Bearer ") + kToken + "\r\n";
  EXPECT_EQ(
      UpgradeStatus(st.port(), Upgrade("/ws/live", st.host(), "Origin: http://evil.example\r\n")),
      403);
  EXPECT_EQ(UpgradeStatus(st.port(), Upgrade("/ws/agent", st.host(),
                                             bearer + "Origin: http://evil.example\r\n")),
            403);
  EXPECT_EQ(
      UpgradeStatus(st.port(), Upgrade("/ws/live", st.host(), "Origin: http://127.0.0.1:1\r\n")),
      403);  // same address, another port: another origin
  EXPECT_EQ(UpgradeStatus(st.port(),
                          Upgrade("/ws/live", st.host(), "Origin: http://" + st.host() + "\r\n")),
            101);
  EXPECT_EQ(UpgradeStatus(st.port(), Upgrade("/ws/live", st.host(), "")), 101);
  EXPECT_EQ(UpgradeStatus(st.port(), Upgrade("/ws/agent", st.host(), bearer)), 101);
}

TEST(Transport, OnlyTheStationsOwnHostNamesAreServed) {
  Station st;
  const std::string port = std::to_string(st.port());
  const std::string rebound =
      Exchange(st.port(), Request("GET", "/api/health", "evil.example:" + port));
  EXPECT_EQ(StatusOf(rebound), 403);
  EXPECT_NE(rebound.find("--allow-host"), std::string::npos) << rebound;
  EXPECT_EQ(UpgradeStatus(st.port(), Upgrade("/ws/live", "evil.example:" + port, "")), 403);
  EXPECT_EQ(StatusOf(Exchange(st.port(), Request("GET", "/api/health", "localhost:" + port))), 200);
  auto options = FastOptions();
  options.allowed_hosts = {"Station.Example"};
  Station named(options);
  EXPECT_EQ(StatusOf(Exchange(named.port(), Request("GET", "/api/health", "station.example"))),
            200);
}

TEST(Transport, EveryResponseCarriesTheSecurityHeaders) {
  Station st;
  for (const std::string target : {"/api/health", "/no/such/thing"}) {
    const std::string reply = Exchange(st.port(), Request("GET", target, st.host()));
    EXPECT_NE(reply.find("X-Content-Type-Options: nosniff"), std::string::npos) << reply;
    EXPECT_NE(reply.find("frame-ancestors 'none'"), std::string::npos) << reply;
  }
}

TEST(Transport, AWrongAgentTokenIsAnsweredLate) {
  Station st;  // 600 ms
  const auto start = Clock::now();
  EXPECT_EQ(UpgradeStatus(st.port(), Upgrade("/ws/agent", st.host(),
                                             "Authorization: Bearer wrong-token-0123456789\r\n")),
            401);
  EXPECT_GE(Clock::now() - start, 550ms);
}

TEST(Transport, ASlowHandlerIsAnsweredPastTheReadDeadline) {
  Station st;  // read deadline 300 ms, the handler takes 700 ms
  const std::string reply = Exchange(st.port(), Request("GET", "/slow", st.host()));
  EXPECT_EQ(StatusOf(reply), 200) << reply;
  EXPECT_NE(reply.find("\"slow\":true"), std::string::npos);
}

TEST(Transport, OutOfDescriptorsTheListenerBacksOff) {
  Station st;
  // Sockets made while descriptors remain; connected once none remain, so
  // that the server's accept fails with EMFILE.
  // The context first: the sockets must be destroyed before it (ThreadSanitizer
  // saw the reverse order read the freed socket service).
  asio::io_context ioc;
  std::vector<tcp::socket> clients;
  for (int i = 0; i < 3; ++i) clients.emplace_back(ioc).open(tcp::v4());
  rlimit saved{};
  ASSERT_EQ(::getrlimit(RLIMIT_NOFILE, &saved), 0);
  // The lowest free descriptor: with the limit there, every new one fails.
  const int lowest_free = ::dup(0);
  ASSERT_GE(lowest_free, 0);
  ::close(lowest_free);
  rlimit tight = saved;
  tight.rlim_cur = static_cast<rlim_t>(lowest_free);
  ASSERT_EQ(::setrlimit(RLIMIT_NOFILE, &tight), 0);
  for (auto& c : clients) c.connect({asio::ip::make_address("127.0.0.1"), st.port()});
  std::this_thread::sleep_for(500ms);
  const int64_t errors = st.srv->metrics().accept_errors.load();
  ASSERT_EQ(::setrlimit(RLIMIT_NOFILE, &saved), 0);
  EXPECT_GE(errors, 1);   // it did run out
  EXPECT_LE(errors, 12);  // 50, 100, 200 ms... apart; a busy loop makes thousands
  // Descriptors back: the waiting connections are served.
  const std::string request = Request("GET", "/api/health", st.host());
  asio::write(clients[0], asio::buffer(request));
  char buf[64] = {};
  boost::system::error_code ec;
  clients[0].read_some(asio::buffer(buf, sizeof buf - 1), ec);
  EXPECT_EQ(StatusOf(buf), 200) << buf;
}

}  // namespace
}  // namespace station
