// A /ws/live WebSocket connection: poses and status out through a bounded
// queue that drops the oldest pose for a slow client; view/shot in. An
// `auth` message makes it an instructor's until its token stops being valid.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <string>
#include <string_view>

#include "server/net/beast.h"
#include "server/net/hub.h"
#include "server/net/server_context.h"
#include "server/net/token_bucket.h"
#include "server/net/websocket_session.h"

namespace station::server::net {

class LiveSession : public WebSocketSession, public LiveClient {
 public:
  LiveSession(AcceptedStream&& accepted, ServerContext& context);
  ~LiveSession() override;

  void Send(std::shared_ptr<const std::string> text, bool droppable) override;
  void Close() override;
  // An instructor's while its token passed a check within the last few
  // seconds (it is checked again every second): expired or revoked tokens
  // lose the rights at the next check, and checks that cannot run (busy
  // pool) fail closed.
  bool instructor() const override;

 private:
  std::shared_ptr<LiveSession> SharedSelf();
  void OnOpen() override;
  void OnMessage(std::string_view text, bool is_text) override;
  void OnEnded(beast::error_code ec) override;
  bool Admit(const Outgoing& message) override;
  void OnClosing() override;
  // Each a step of OnMessage: over the rate, a view id, the auth extension.
  bool WithinRate();
  bool KnownView(const core::BrowserMessage& message);
  void Authenticate(std::string token);
  void Reply(std::string text);
  // Checks the token of the current auth again, every second.
  void ScheduleRecheck();
  void Recheck();
  // The worker's answer for the token of auth number `generation`.
  void OnChecked(uint64_t generation, bool ok, bool first);

  bool counted_ = false;  // in the live_clients gauge
  TokenBucket bucket_;
  int64_t last_rate_error_us_ = INT64_MIN;
  std::atomic<bool> instructor_{false};
  // The steady time (us) until which the last passed check vouches.
  std::atomic<int64_t> vouched_until_us_{0};
  // Counts auth messages: a check's answer for an older token is dropped.
  std::atomic<uint64_t> auth_generation_{0};
  std::string token_;  // of the current auth; on the strand
  asio::steady_timer recheck_timer_;
};

}  // namespace station::server::net
