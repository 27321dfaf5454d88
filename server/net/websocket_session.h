// What the /ws/agent and /ws/live sessions share: the stream on its strand,
// the accept, the read loop, a bounded write queue and the close handshake.
// The sessions add their message handling and queue policy through hooks.
#pragma once

#include <cstddef>
#include <deque>
#include <memory>
#include <string>
#include <string_view>
#include <utility>
#include <variant>

#include "server/net/beast.h"
#include "server/net/server_context.h"
#include "server/net/stream.h"

namespace station::server::net {

// All members run on the session's strand except Post and PostClose.
class WebSocketSession : public std::enable_shared_from_this<WebSocketSession> {
 public:
  virtual ~WebSocketSession() = default;
  WebSocketSession(const WebSocketSession&) = delete;
  WebSocketSession& operator=(const WebSocketSession&) = delete;

  // Accepts the upgrade (any token was checked by the HTTP session).
  void Run(BeastRequest request);

 protected:
  // One queued text message; `droppable` ones (poses) may give way to newer.
  struct Outgoing {
    std::shared_ptr<const std::string> text;
    bool droppable = false;
  };

  // `kind` names the session in logs ("agent", "live").
  WebSocketSession(AcceptedStream&& accepted, ServerContext& context, const char* kind);

  // The handshake succeeded: register with the hub, greet, start reading.
  virtual void OnOpen() = 0;
  // A complete message (`is_text`: a text frame, else binary).
  virtual void OnMessage(std::string_view text, bool is_text) = 0;
  // The read loop ended (`ec`: why); called once, nothing is read after it.
  virtual void OnEnded(beast::error_code ec) = 0;
  // Whether `message` may join the queue, dropping others to make room
  // (DropOldestDroppable). Called only while not closing.
  virtual bool Admit(const Outgoing& message) = 0;
  // Closing began (before the close frame is sent).
  virtual void OnClosing() {}

  // Starts reading (from OnOpen).
  void DoRead();
  // Queues a message on the strand; thread-safe.
  void Post(Outgoing message);
  // Queues a message; no-op while closing.
  void Queue(Outgoing message);
  // Sends a close frame with `reason` after the message in flight; thread-safe.
  void PostClose(websocket::close_reason reason);

  // Queued messages, the one in flight included, and those waiting behind it.
  size_t queued() const { return outbox_.size(); }
  size_t waiting() const { return outbox_.size() - (writing_ ? 1 : 0); }
  // Drops the oldest waiting (never the in-flight) droppable message; false
  // if none waits.
  bool DropOldestDroppable();

  bool closing() const { return closing_; }
  ServerContext& context() { return context_; }
  const std::string& remote() const { return remote_; }
  asio::any_io_executor executor();
  tcp::socket& socket();

 private:
  void OnAccept(beast::error_code ec);
  void OnRead(beast::error_code ec, size_t bytes);
  void DoWrite();
  void OnWrite(beast::error_code ec, size_t bytes);
  void StartClose(websocket::close_reason reason);
  void DoClose();

  // Runs `f` on the WebSocket stream, plain or TLS.
  template <class F>
  decltype(auto) Visit(F&& f) {
    return std::visit(std::forward<F>(f), ws_);
  }

  std::variant<websocket::stream<beast::tcp_stream>, websocket::stream<TlsStream>> ws_;
  std::shared_ptr<const void> slot_;  // under the connection caps while open
  beast::flat_buffer buffer_;
  ServerContext& context_;
  const char* kind_;
  std::string remote_;
  std::deque<Outgoing> outbox_;  // front is in flight while writing_
  bool writing_ = false;
  bool closing_ = false;
  bool ended_ = false;  // the read loop ended
  websocket::close_reason close_reason_;
};

}  // namespace station::server::net
