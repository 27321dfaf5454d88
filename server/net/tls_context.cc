// OpenSSL through Asio's context.
#include "server/net/tls_context.h"

#include <openssl/ssl.h>

#include <boost/asio/ssl/context.hpp>

namespace station::server::net {
namespace ssl = boost::asio::ssl;

core::Result<std::shared_ptr<ssl::context>> MakeServerTlsContext(
    const std::filesystem::path& cert_pem, const std::filesystem::path& key_pem) {
  auto context = std::make_shared<ssl::context>(ssl::context::tls_server);
  // No SSLv3/TLS 1.0/1.1: every client here (agents, current browsers) speaks 1.2+.
  SSL_CTX_set_min_proto_version(context->native_handle(), TLS1_2_VERSION);
  context->set_options(ssl::context::default_workarounds | ssl::context::single_dh_use);
  boost::system::error_code ec;
  context->use_certificate_chain_file(cert_pem.string(), ec);
  if (ec) return core::Fail("--tls-cert " + cert_pem.string() + ": " + ec.message());
  context->use_private_key_file(key_pem.string(), ssl::context::pem, ec);
  if (ec) return core::Fail("--tls-key " + key_pem.string() + ": " + ec.message());
  if (SSL_CTX_check_private_key(context->native_handle()) != 1) {
    return core::Fail("--tls-key " + key_pem.string() + " does not belong to the certificate " +
                      cert_pem.string());
  }
  return context;
}

}  // namespace station::server::net
