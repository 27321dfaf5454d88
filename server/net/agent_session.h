// A /ws/agent WebSocket connection: hello, frames, ping/pong clock offset,
// config pushes and error answers (spec section 1).
#pragma once

#include <memory>
#include <optional>
#include <string>
#include <string_view>

#include "core/agent_reply.h"
#include "server/net/beast.h"
#include "server/net/hub.h"
#include "server/net/server_context.h"
#include "server/net/websocket_session.h"

namespace station::server::net {

class AgentSession : public WebSocketSession, public AgentLink {
 public:
  AgentSession(AcceptedStream&& accepted, ServerContext& context);
  ~AgentSession() override;

  void Send(std::string text) override;
  void Close() override;
  void Replace() override;

 private:
  std::shared_ptr<AgentSession> SharedSelf();
  void OnOpen() override;
  void OnMessage(std::string_view text, bool is_text) override;
  void OnEnded(beast::error_code ec) override;
  bool Admit(const Outgoing& message) override;
  void OnClosing() override;

  void Handle(std::string_view text, int64_t receipt_us);
  void HandleHello(const core::HelloMessage& hello);
  void HandlePreview(const core::PreviewMessage& preview);
  void HandlePong(const core::PongMessage& pong);
  // Colour tuning: the agent's config report, or its refusal of a push.
  void HandleReply(const core::Result<core::AgentReply>& reply);
  // True when `camera` is the one this connection said hello for; else rejects.
  bool IsOwnCamera(const char* kind, const std::string& camera);
  void Reject(const std::string& message);
  void QueueText(std::string text);
  void SendPing();
  void SchedulePing();

  asio::steady_timer ping_timer_;
  std::optional<size_t> camera_;
  int64_t rejected_ = 0;
};

}  // namespace station::server::net
