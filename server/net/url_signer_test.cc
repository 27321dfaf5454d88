// Tests of the signed preview URLs.
#include "server/net/url_signer.h"

#include <gtest/gtest.h>

namespace station::server::net {
namespace {

// "exp=S&sig=HEX" -> {S, HEX}
std::pair<std::string, std::string> Split(const std::string& query) {
  const size_t amp = query.find('&');
  return {query.substr(4, amp - 4), query.substr(amp + 5)};
}

TEST(UrlSigner, AcceptsItsOwnSignatureUntilItExpires) {
  UrlSigner signer;
  const auto [exp, sig] = Split(signer.Sign("/api/cameras/left/preview.jpg", 1000));
  EXPECT_EQ(exp, "1000");
  EXPECT_TRUE(signer.Verify("/api/cameras/left/preview.jpg", exp, sig, 999));
  EXPECT_TRUE(signer.Verify("/api/cameras/left/preview.jpg", exp, sig, 1000));
  EXPECT_FALSE(signer.Verify("/api/cameras/left/preview.jpg", exp, sig, 1001));  // expired
}

TEST(UrlSigner, RefusesAnotherPathExpiryOrKey) {
  UrlSigner signer;
  const auto [exp, sig] = Split(signer.Sign("/api/cameras/left/preview.jpg", 1000));
  EXPECT_FALSE(signer.Verify("/api/cameras/right/preview.jpg", exp, sig, 0));
  EXPECT_FALSE(signer.Verify("/api/cameras/left/preview.jpg", "2000", sig, 0));
  EXPECT_FALSE(signer.Verify("/api/cameras/left/preview.jpg", "1000x", sig, 0));
  EXPECT_FALSE(signer.Verify("/api/cameras/left/preview.jpg", exp, sig.substr(1), 0));
  EXPECT_FALSE(signer.Verify("/api/cameras/left/preview.jpg", exp, "", 0));
  UrlSigner other;  // another process (a restart): another key
  EXPECT_FALSE(other.Verify("/api/cameras/left/preview.jpg", exp, sig, 0));
}

}  // namespace
}  // namespace station::server::net
