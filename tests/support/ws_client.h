// A small WebSocket and HTTP client on Boost.Beast for loopback tests and
// benchmarks: each WsClient runs its own I/O thread, queues what it receives
// and waits with timeouts.
#pragma once

#include <chrono>
#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <utility>

namespace station::testing {

struct WsConnectOptions {
  std::string target = "/ws/live";
  std::string bearer_token;      // sent as Authorization: Bearer ...
  bool read = true;              // false: never read (a "slow" client)
  int receive_buffer_bytes = 0;  // > 0: SO_RCVBUF, to make a slow client stall fast
};

class WsClient {
 public:
  // Connects to 127.0.0.1:port. On failure returns null and sets `error` and,
  // when the server answered the upgrade with HTTP, `http_status`.
  static std::unique_ptr<WsClient> Connect(uint16_t port, const WsConnectOptions& options,
                                           std::string* error = nullptr,
                                           int* http_status = nullptr);
  ~WsClient();

  void Send(std::string text);  // thread-safe, asynchronous, in order
  // The next text received, or nullopt after `timeout` or once closed.
  std::optional<std::string> Next(std::chrono::milliseconds timeout);
  // Like Next, with the steady-clock time (us) at which it was read off the socket.
  std::optional<std::pair<std::string, int64_t>> NextTimed(std::chrono::milliseconds timeout);
  // Waits up to `timeout` for the server's close; its close code, or -1.
  int WaitClosed(std::chrono::milliseconds timeout);
  void Close();  // sends a normal close frame and waits briefly
  int64_t received() const;

 private:
  struct Impl;
  explicit WsClient(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

struct HttpResult {
  int status = 0;
  std::string content_type;
  std::string body;
};

// A blocking HTTP/1.1 request to 127.0.0.1:port (connection closed after).
HttpResult HttpRequest(uint16_t port, const std::string& method, const std::string& target,
                       const std::map<std::string, std::string>& headers = {},
                       const std::string& body = "");

}  // namespace station::testing
