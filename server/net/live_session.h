// A /ws/live WebSocket connection: poses and status out through a bounded
// queue that drops the oldest pose for a slow client; view/shot in.
#pragma once

#include <deque>
#include <memory>
#include <string>

#include "server/net/beast.h"
#include "server/net/hub.h"
#include "server/net/server_context.h"

namespace station::server {

class LiveSession : public LiveClient, public std::enable_shared_from_this<LiveSession> {
 public:
  LiveSession(tcp::socket&& socket, ServerContext& context);
  ~LiveSession() override;

  void Run(BeastRequest request);
  void Send(std::shared_ptr<const std::string> text, bool droppable) override;
  void Close() override;

 private:
  struct Outgoing {
    std::shared_ptr<const std::string> text;
    bool droppable;
  };
  void OnAccept(beast::error_code ec);
  void DoRead();
  void OnRead(beast::error_code ec, size_t bytes);
  void Queue(Outgoing message);
  void DoWrite();
  void OnWrite(beast::error_code ec, size_t bytes);
  void DoClose();

  websocket::stream<beast::tcp_stream> ws_;
  beast::flat_buffer buffer_;
  ServerContext& context_;
  std::deque<Outgoing> outbox_;  // front is in flight while writing_
  bool writing_ = false;
  bool closing_ = false;
  bool counted_ = false;  // in the live_clients gauge
  std::string remote_;
};

}  // namespace station::server
