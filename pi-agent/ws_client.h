// The agent's WebSocket link to the server (spec section 1): bearer token,
// hello, frames through a bounded drop-oldest queue, ping -> pong with clock
// offset estimation, `still` requests, and reconnection with exponential
// backoff. Network I/O runs on its own thread. HttpPost: the still uploads.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>

#include "core/protocol.h"
#include "core/result.h"
#include "pi-agent/clock_offset.h"
#include "pi-agent/tls_verify.h"

namespace station::agent {

// ws://HOST:PORT[/PATH][?QUERY] or wss://...; the path defaults to
// /ws/agent, the port to 80 (ws) or 443 (wss).
struct WsUrl {
  std::string host;
  std::string port;
  std::string target;  // path and query
  bool tls = false;    // wss://: TLS, verified as TlsVerify says

  std::string Text() const;  // the URL again, for messages
};
core::Result<WsUrl> ParseWsUrl(const std::string& url);

struct WsClientOptions {
  std::string url;
  std::string token;              // sent as "Authorization: Bearer TOKEN" when not empty
  TlsVerify tls;                  // wss:// only: how the server's certificate is checked
  core::HelloMessage hello;       // sent first on every connection
  size_t max_queued_frames = 64;  // about 2 s at 30 fps; older frames are dropped
  std::chrono::milliseconds connect_timeout{3000};  // TCP connect + WebSocket handshake
  int max_retries = -1;  // consecutive failed connection attempts before giving up; -1 = never
  std::chrono::milliseconds initial_backoff{100};
  std::chrono::milliseconds max_backoff{5000};
  std::chrono::milliseconds rtt_ping_interval{
      1000};                                      // WebSocket ping frames to measure the round trip
  std::chrono::milliseconds idle_timeout{10000};  // no data from the server this long = a dead link
  // Called on the network thread after each hello: a message to send next
  // (the agent's config in force); empty: none.
  std::function<std::string()> after_hello;

  core::Status Validate() const;
};

struct WsClientStats {
  int64_t frames_sent = 0;
  int64_t frames_dropped = 0;   // dropped from the queue while the link stalled or was down
  int64_t connections = 0;      // successful handshakes
  int64_t failed_attempts = 0;  // connection attempts that failed
  int64_t pings = 0;
  int64_t configs = 0;
  bool connected = false;
};

// One HTTP/1.1 POST to the server the agent streams to (same host and
// port), e.g. a still upload; `timeout` bounds connect, write and read each.
struct HttpPostResult {
  int status = 0;
  std::string body;
};
// With server.tls: HTTPS, the certificate checked as `tls` says.
core::Result<HttpPostResult> HttpPost(const WsUrl& server, const std::string& token,
                                      const std::string& target, const std::string& content_type,
                                      const std::string& body, std::chrono::milliseconds timeout,
                                      const TlsVerify& tls = {});

// Thread-safe: Send*() from the capture thread, callbacks on the network thread.
class WsClient {
 public:
  // A `config` message; returns the answer to send (the config now in force,
  // or an `error`), empty for none.
  using ConfigHandler = std::function<std::string(const core::ConfigMessage&)>;
  // A `still` request (upload a full-resolution frame); must return quickly.
  using StillHandler = std::function<void(const core::StillRequestMessage&)>;

  explicit WsClient(WsClientOptions options, ConfigHandler on_config = {},
                    StillHandler on_still = {});
  ~WsClient();
  WsClient(const WsClient&) = delete;
  WsClient& operator=(const WsClient&) = delete;

  // Validates options and starts the network thread (it connects in the
  // background, retrying with backoff).
  core::Status Start();
  // Queues one encoded frame message; drops the oldest queued frame if full.
  void SendFrame(std::string message);
  // Replaces any preview not yet sent (previews are never queued up).
  void SendPreview(std::string message);
  // Capture instant on the server's clock: local + estimated offset. Before
  // the first ping, falls back to the system clock (assumes NTP-synchronised
  // hosts) so timestamps are never wildly off.
  int64_t ServerTimeUs(int64_t local_monotonic_us) const;
  std::optional<int64_t> ClockOffsetUs() const;
  // Set once max_retries consecutive attempts failed; the thread then stops.
  bool gave_up() const { return gave_up_.load(); }
  std::string last_error() const;
  WsClientStats stats() const;
  // Sends what is queued (up to `drain`), a close frame, and joins the thread.
  void Stop(std::chrono::milliseconds drain = std::chrono::milliseconds(2000));

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::atomic<bool> gave_up_{false};
};

}  // namespace station::agent
