// A /ws/live WebSocket connection: poses and status out through a bounded
// queue that drops the oldest pose for a slow client; view/shot in.
#pragma once

#include <memory>
#include <string>
#include <string_view>

#include "server/net/beast.h"
#include "server/net/hub.h"
#include "server/net/server_context.h"
#include "server/net/websocket_session.h"

namespace station::server::net {

class LiveSession : public WebSocketSession, public LiveClient {
 public:
  LiveSession(AcceptedStream&& accepted, ServerContext& context);
  ~LiveSession() override;

  void Send(std::shared_ptr<const std::string> text, bool droppable) override;
  void Close() override;

 private:
  std::shared_ptr<LiveSession> SharedSelf();
  void OnOpen() override;
  void OnMessage(std::string_view text, bool is_text) override;
  void OnEnded(beast::error_code ec) override;
  bool Admit(const Outgoing& message) override;
  void OnClosing() override;

  bool counted_ = false;  // in the live_clients gauge
};

}  // namespace station::server::net
