// TLS for the station's one port: the server's OpenSSL context from a PEM
// certificate and key (docs/server.md, "Trust model").
#pragma once

#include <filesystem>
#include <memory>

#include "core/result.h"

namespace boost::asio::ssl {
class context;
}

namespace station::server::net {

// A server context (TLS 1.2 and later) with the certificate chain and private
// key of the given PEM files. Error names the file that failed and why.
core::Result<std::shared_ptr<boost::asio::ssl::context>> MakeServerTlsContext(
    const std::filesystem::path& cert_pem, const std::filesystem::path& key_pem);

}  // namespace station::server::net
