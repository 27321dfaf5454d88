// HTTPS and WSS end to end (issue 15): a server with the `--tls auto`
// certificate, an HTTPS client verifying it, the real agent client pinned
// to its fingerprint or trusting it as a CA file, and refusals for a wrong
// pin, no trust at all, and plain HTTP on the TLS port.
#include <gtest/gtest.h>
#include <unistd.h>

#include <boost/asio/connect.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ssl.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/ssl.hpp>
#include <chrono>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <thread>

#include "core/io/tls_fingerprint.h"
#include "core/rigid_fit.h"
#include "pi-agent/ws_client.h"
#include "server/app/self_signed_cert.h"
#include "server/station_server.h"

namespace station {
namespace {

using namespace std::chrono_literals;
namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
using tcp = asio::ip::tcp;

constexpr char kToken[] = "tls-test-agent-token-0123";

struct TlsStation {
  TlsStation() {
    dir =
        std::filesystem::temp_directory_path() / ("station_tls_e2e_" + std::to_string(::getpid()));
    std::filesystem::remove_all(dir);
    auto files = server::app::ResolveTls("auto", "", "", dir);
    EXPECT_TRUE(files.ok()) << files.error().message;
    cert = files->cert;
    fingerprint = core::CertificateFingerprintOfFile(cert).value();
    server::StationServerOptions o;
    o.port = 0;
    o.agent_token = kToken;
    o.tls_cert = files->cert;
    o.tls_key = files->key;
    srv = std::make_unique<server::StationServer>(core::Calibration{}, core::ThesisProbe(), o);
    auto status = srv->Start();
    EXPECT_TRUE(status.ok()) << status.error().message;
  }
  ~TlsStation() {
    srv.reset();
    std::filesystem::remove_all(dir);
  }
  std::string wss() const { return "wss://127.0.0.1:" + std::to_string(srv->port()); }

  std::filesystem::path dir, cert;
  std::string fingerprint;
  std::unique_ptr<server::StationServer> srv;
};

// GET over HTTPS, trusting `ca` and checking the name "localhost".
http::response<http::string_body> HttpsGet(uint16_t port, const std::filesystem::path& ca,
                                           const std::string& target) {
  asio::io_context ioc;
  asio::ssl::context ctx(asio::ssl::context::tls_client);
  ctx.load_verify_file(ca.string());
  ctx.set_verify_mode(asio::ssl::verify_peer);
  beast::ssl_stream<beast::tcp_stream> stream(ioc, ctx);
  stream.set_verify_callback(asio::ssl::host_name_verification("localhost"));
  beast::get_lowest_layer(stream).expires_after(5s);
  beast::get_lowest_layer(stream).connect(tcp::endpoint(asio::ip::make_address("127.0.0.1"), port));
  stream.handshake(asio::ssl::stream_base::client);
  http::request<http::empty_body> req{http::verb::get, target, 11};
  req.set(http::field::host, "localhost:" + std::to_string(port));
  http::write(stream, req);
  beast::flat_buffer buffer;
  http::response<http::string_body> res;
  http::read(stream, buffer, res);
  return res;
}

// The real agent client against the station, one attempt.
std::unique_ptr<agent::WsClient> Agent(const TlsStation& st, agent::TlsVerify tls) {
  agent::WsClientOptions o;
  o.url = st.wss();
  o.token = kToken;
  o.tls = std::move(tls);
  o.hello = core::HelloMessage{"left", 640, 480, 30.0, "tls-test"};
  o.max_retries = 0;
  auto client = std::make_unique<agent::WsClient>(o);
  auto started = client->Start();
  EXPECT_TRUE(started.ok()) << started.error().message;
  return client;
}

bool WaitFor(const std::function<bool()>& done) {
  for (int i = 0; i < 500 && !done(); ++i) std::this_thread::sleep_for(10ms);
  return done();
}

TEST(Tls, HttpsServesTheHealthWithTheFingerprint) {
  TlsStation st;
  const auto res = HttpsGet(st.srv->port(), st.cert, "/api/health");
  ASSERT_EQ(res.result_int(), 200u);
  const auto health = nlohmann::json::parse(res.body());
  EXPECT_EQ(health["tls"]["fingerprint_sha256"], st.fingerprint);
  EXPECT_EQ(res["X-Content-Type-Options"], "nosniff");
}

TEST(Tls, APinnedAgentConnectsOverWss) {
  TlsStation st;
  auto client = Agent(st, {.ca_file = "", .pin_sha256 = st.fingerprint});
  EXPECT_TRUE(WaitFor([&] { return client->stats().connected; })) << client->last_error();
  EXPECT_TRUE(WaitFor([&] { return client->ClockOffsetUs().has_value(); }));  // the server's ping
  client->Stop();
}

TEST(Tls, AnAgentTrustingTheCertificateAsCaConnects) {
  TlsStation st;
  auto client = Agent(st, {.ca_file = st.cert.string(), .pin_sha256 = ""});
  EXPECT_TRUE(WaitFor([&] { return client->stats().connected; })) << client->last_error();
  client->Stop();
}

TEST(Tls, AWrongPinIsRefusedAndNamesBothFingerprints) {
  TlsStation st;
  const std::string wrong(64, 'a');
  auto client = Agent(st, {.ca_file = "", .pin_sha256 = wrong});
  ASSERT_TRUE(WaitFor([&] { return client->gave_up(); }));
  EXPECT_FALSE(client->stats().connected);
  EXPECT_EQ(client->stats().connections, 0);
  const std::string error = client->last_error();
  EXPECT_NE(error.find("not the pinned " + wrong), std::string::npos) << error;
  EXPECT_NE(error.find(st.fingerprint), std::string::npos) << error;
}

TEST(Tls, NoTrustIsRefused) {
  TlsStation st;
  auto client = Agent(st, {});  // the system's CAs never issued a self-signed cert
  ASSERT_TRUE(WaitFor([&] { return client->gave_up(); }));
  EXPECT_NE(client->last_error().find("certificate verify failed"), std::string::npos)
      << client->last_error();
}

TEST(Tls, PlainHttpOnTheTlsPortGetsNoAnswer) {
  TlsStation st;
  asio::io_context ioc;
  beast::tcp_stream stream(ioc);
  stream.expires_after(5s);
  stream.connect(tcp::endpoint(asio::ip::make_address("127.0.0.1"), st.srv->port()));
  http::request<http::empty_body> req{http::verb::get, "/api/health", 11};
  req.set(http::field::host, "127.0.0.1");
  http::write(stream, req);
  beast::flat_buffer buffer;
  http::response<http::string_body> res;
  beast::error_code ec;
  http::read(stream, buffer, res, ec);
  EXPECT_TRUE(ec);  // no HTTP comes back: the bytes were no TLS handshake
}

TEST(Tls, PlainHttpIsForLoopbackOnly) {
  server::StationServerOptions o;
  o.agent_token = kToken;
  o.bind_address = "0.0.0.0";
  auto refused = o.Validate();
  ASSERT_FALSE(refused.ok());
  EXPECT_NE(refused.error().message.find("--tls auto"), std::string::npos);
  o.bind_address = "::1";
  EXPECT_TRUE(o.Validate().ok());
  o.bind_address = "0.0.0.0";
  o.tls_cert = "cert.pem";
  o.tls_key = "key.pem";
  EXPECT_TRUE(o.Validate().ok());
}

}  // namespace
}  // namespace station
