// A connection's byte stream, plain TCP (loopback without TLS) or TLS over
// TCP, and the slot it holds under the connection caps. For the network
// layer's .cc files only (Beast and OpenSSL headers are heavy).
#pragma once

#include <boost/beast/ssl.hpp>
#include <memory>
#include <utility>
#include <variant>

#include "server/net/beast.h"

namespace station::server::net {

namespace ssl = boost::asio::ssl;
using TlsStream = beast::ssl_stream<beast::tcp_stream>;
using AnyStream = std::variant<beast::tcp_stream, TlsStream>;

// What the listener hands to a session, and an HTTP session on to the
// WebSocket session it upgrades to.
struct AcceptedStream {
  AnyStream stream;
  std::shared_ptr<const void> slot;  // ConnectionLimiter: released with the last owner
};

// The TCP stream under either kind (deadlines, the socket).
inline beast::tcp_stream& TcpOf(AnyStream& stream) {
  return std::visit([](auto& s) -> beast::tcp_stream& { return beast::get_lowest_layer(s); },
                    stream);
}

inline bool IsTls(const AnyStream& stream) { return std::holds_alternative<TlsStream>(stream); }

}  // namespace station::server::net
