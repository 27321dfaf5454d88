// HMAC-signed, expiring URLs.
#include "server/net/url_signer.h"

#include <sodium.h>

#include <charconv>

#include "core/check.h"

namespace station::server::net {

UrlSigner::UrlSigner() {
  STATION_CHECK(sodium_init() >= 0, "libsodium failed to initialise");
  static_assert(sizeof key_ == crypto_auth_hmacsha256_KEYBYTES);
  crypto_auth_hmacsha256_keygen(key_.data());
}

std::string UrlSigner::Mac(std::string_view path, int64_t expires_s) const {
  const std::string message = std::string(path) + "\n" + std::to_string(expires_s);
  unsigned char mac[crypto_auth_hmacsha256_BYTES];
  crypto_auth_hmacsha256(mac, reinterpret_cast<const unsigned char*>(message.data()),
                         message.size(), key_.data());
  char hex[2 * sizeof mac + 1];
  sodium_bin2hex(hex, sizeof hex, mac, sizeof mac);
  return hex;
}

std::string UrlSigner::Sign(std::string_view path, int64_t expires_s) const {
  return "exp=" + std::to_string(expires_s) + "&sig=" + Mac(path, expires_s);
}

bool UrlSigner::Verify(std::string_view path, std::string_view exp, std::string_view sig,
                       int64_t now_s) const {
  int64_t expires_s = 0;
  const auto [end, ec] = std::from_chars(exp.data(), exp.data() + exp.size(), expires_s);
  if (ec != std::errc() || end != exp.data() + exp.size() || expires_s < now_s) return false;
  const std::string expected = Mac(path, expires_s);
  return sig.size() == expected.size() &&
         sodium_memcmp(sig.data(), expected.data(), expected.size()) == 0;
}

}  // namespace station::server::net
