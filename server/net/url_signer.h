// Short-lived signed URLs for resources an <img> must load without an
// Authorization header (camera previews: images of the room).
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <string_view>

namespace station::server::net {

// Thread-safe (immutable after construction). HMAC-SHA256 (libsodium) of
// the path and expiry under a key drawn at construction, so a restart
// invalidates every URL handed out.
class UrlSigner {
 public:
  UrlSigner();
  // The query string "exp=S&sig=HEX" that makes `path` valid until
  // `expires_s` (Unix seconds).
  std::string Sign(std::string_view path, int64_t expires_s) const;
  // Whether `exp` and `sig` (as the query carried them) sign `path` and
  // `exp` is not past `now_s`.
  bool Verify(std::string_view path, std::string_view exp, std::string_view sig,
              int64_t now_s) const;

 private:
  std::string Mac(std::string_view path, int64_t expires_s) const;
  std::array<unsigned char, 32> key_{};
};

}  // namespace station::server::net
