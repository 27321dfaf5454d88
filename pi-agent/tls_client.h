// The agent's TLS client side (Beast/OpenSSL): contexts and per-connection
// verification as TlsVerify says, and handshake failures in words.
#pragma once

// Every target that compiles Asio code defines this (CMake): one binary may
// link the agent and the server, and Asio's inline code differs without it.
#ifndef BOOST_ASIO_NO_DEPRECATED
#error "BOOST_ASIO_NO_DEPRECATED must be defined for every Asio user (see pi-agent/CMakeLists.txt)"
#endif

#include <boost/beast/core/tcp_stream.hpp>
#include <boost/beast/ssl.hpp>
#include <memory>
#include <string>

#include "core/result.h"
#include "pi-agent/tls_verify.h"

namespace station::agent {

// A client context for `verify` (TLS 1.2 and later). Error: unreadable CA file.
core::Result<std::shared_ptr<boost::asio::ssl::context>> MakeClientTlsContext(
    const TlsVerify& verify);

// What the verification saw, for a clear error after a failed handshake.
struct TlsCheck {
  std::string presented_sha256;  // the server's certificate, once seen
  bool pin_mismatch = false;
};

// Sets SNI and the verification of `stream` for `host`: the pin (leaf
// certificate only) or the CA chain plus host name. `check` is filled as
// the handshake runs; it must outlive the handshake.
core::Status PrepareTlsStream(boost::beast::ssl_stream<boost::beast::tcp_stream>& stream,
                              const std::string& host, const TlsVerify& verify,
                              std::shared_ptr<TlsCheck> check);

// A handshake failure in words: the pin mismatch with both fingerprints, or
// OpenSSL's reason (e.g. "certificate verify failed").
std::string DescribeTlsFailure(const boost::system::error_code& ec, const TlsVerify& verify,
                               const TlsCheck& check);

}  // namespace station::agent
