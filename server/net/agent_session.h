// A /ws/agent WebSocket connection: hello, frames, ping/pong clock offset,
// config pushes and error answers (spec section 1).
#pragma once

#include <deque>
#include <memory>
#include <optional>
#include <string>

#include "server/net/beast.h"
#include "server/net/hub.h"
#include "server/net/server_context.h"

namespace station::server {

class AgentSession : public AgentLink, public std::enable_shared_from_this<AgentSession> {
 public:
  AgentSession(tcp::socket&& socket, ServerContext& context);
  ~AgentSession() override;

  // Accepts the upgrade (the token was checked by the HTTP session).
  void Run(BeastRequest request);

  void Send(std::string text) override;
  void Close() override;
  void Replace() override;

 private:
  void OnAccept(beast::error_code ec);
  void DoRead();
  void OnRead(beast::error_code ec, size_t bytes);
  void Handle(std::string_view text, int64_t receipt_us);
  void HandleHello(const core::HelloMessage& hello);
  void HandlePreview(const core::PreviewMessage& preview);
  // True when `camera` is the one this connection said hello for; else rejects.
  bool IsOwnCamera(const char* kind, const std::string& camera);
  void Reject(const std::string& message);
  void Queue(std::string text);
  void DoWrite();
  void OnWrite(beast::error_code ec, size_t bytes);
  void SendPing();
  void SchedulePing();
  void StartClose(websocket::close_reason reason);
  void DoClose();
  void Finish();

  websocket::stream<beast::tcp_stream> ws_;
  beast::flat_buffer buffer_;
  ServerContext& context_;
  net::steady_timer ping_timer_;
  std::deque<std::string> outbox_;  // front is in flight while writing_
  bool writing_ = false;
  bool closing_ = false;
  bool finished_ = false;
  websocket::close_reason close_reason_;
  std::optional<size_t> camera_;
  std::string remote_;
  int64_t rejected_ = 0;
};

}  // namespace station::server
