// Client-side verification with Asio's ssl::context and OpenSSL callbacks.
#include "pi-agent/tls_client.h"

#include <openssl/ssl.h>
#include <openssl/x509.h>

#include <boost/asio/ip/address.hpp>
#include <boost/asio/ssl/host_name_verification.hpp>
#include <filesystem>

#include "core/io/tls_fingerprint.h"

namespace station::agent {

namespace ssl = boost::asio::ssl;

core::Status TlsVerify::Validate() const {
  if (!ca_file.empty() && !pin_sha256.empty())
    return core::Fail("--ca and --pin: give one of them, not both");
  if (!pin_sha256.empty() && core::NormalizeFingerprint(pin_sha256).empty()) {
    return core::Fail("--pin '" + pin_sha256 +
                      "': expected the certificate's SHA-256, 64 hex digits (':' allowed), as "
                      "station-server prints it at start");
  }
  std::error_code ec;
  if (!ca_file.empty() && !std::filesystem::is_regular_file(ca_file, ec))
    return core::Fail("--ca " + ca_file + ": no such file");
  return core::OkStatus();
}

core::Result<std::shared_ptr<ssl::context>> MakeClientTlsContext(const TlsVerify& verify) {
  auto context = std::make_shared<ssl::context>(ssl::context::tls_client);
  SSL_CTX_set_min_proto_version(context->native_handle(), TLS1_2_VERSION);
  boost::system::error_code ec;
  if (!verify.ca_file.empty()) {
    context->load_verify_file(verify.ca_file, ec);
    if (ec) return core::Fail("--ca " + verify.ca_file + ": " + ec.message());
  } else if (verify.pin_sha256.empty()) {
    context->set_default_verify_paths(ec);
    if (ec) return core::Fail("TLS: cannot load the system's CA certificates: " + ec.message());
  }
  context->set_verify_mode(ssl::verify_peer);
  return context;
}

core::Status PrepareTlsStream(boost::beast::ssl_stream<boost::beast::tcp_stream>& stream,
                              const std::string& host, const TlsVerify& verify,
                              std::shared_ptr<TlsCheck> check) {
  boost::system::error_code ec;
  boost::asio::ip::make_address(host, ec);
  // SNI takes names only, not IP literals (RFC 6066).
  if (ec && SSL_set_tlsext_host_name(stream.native_handle(), host.c_str()) != 1)
    return core::Fail("TLS: cannot set the server name '" + host + "'");
  if (!verify.pin_sha256.empty()) {
    // The pin replaces the chain: the leaf is the server's own certificate
    // (self-signed), trusted by its fingerprint alone, whatever issued it.
    const std::string pin = core::NormalizeFingerprint(verify.pin_sha256);
    stream.set_verify_callback([pin, check](bool, ssl::verify_context& ctx) {
      X509_STORE_CTX* store = ctx.native_handle();
      if (X509_STORE_CTX_get_error_depth(store) > 0) return true;
      check->presented_sha256 =
          core::CertificateFingerprint(X509_STORE_CTX_get_current_cert(store));
      check->pin_mismatch = check->presented_sha256 != pin;
      return !check->pin_mismatch;
    });
    return core::OkStatus();
  }
  auto by_name = ssl::host_name_verification(host);
  stream.set_verify_callback([by_name, check](bool preverified, ssl::verify_context& ctx) mutable {
    X509_STORE_CTX* store = ctx.native_handle();
    if (X509_STORE_CTX_get_error_depth(store) == 0)
      check->presented_sha256 =
          core::CertificateFingerprint(X509_STORE_CTX_get_current_cert(store));
    return by_name(preverified, ctx);
  });
  return core::OkStatus();
}

std::string DescribeTlsFailure(const boost::system::error_code& ec, const TlsVerify& verify,
                               const TlsCheck& check) {
  if (check.pin_mismatch) {
    return "TLS: the server's certificate has SHA-256 " + check.presented_sha256 +
           ", not the pinned " + core::NormalizeFingerprint(verify.pin_sha256) +
           " (--pin); is this the station server?";
  }
  std::string text = "TLS handshake failed: " + ec.message();
  if (!check.presented_sha256.empty()) {
    text += " (server certificate SHA-256 " + check.presented_sha256 + "; trust it with " +
            (verify.ca_file.empty() ? "--ca FILE or --pin" : "another --ca, or --pin") + ")";
  }
  return text;
}

}  // namespace station::agent
