// A /ws/live WebSocket connection: poses and status out through a bounded
// queue that drops the oldest pose for a slow client; view/shot in.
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
  bool instructor() const override { return instructor_.load(); }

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

  bool counted_ = false;  // in the live_clients gauge
  TokenBucket bucket_;
  int64_t last_rate_error_us_ = INT64_MIN;
  std::atomic<bool> instructor_{false};
};

}  // namespace station::server::net
