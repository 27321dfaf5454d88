// Tests of password hashing, account rules and tokens.
#include "server/sessions/password.h"

#include <gtest/gtest.h>

#include <set>

namespace station::server::sessions {
namespace {

TEST(HashPassword, VerifiesOnlyTheRightPassword) {
  auto hash = HashPassword("correct horse battery", PasswordHashOptions::Minimum());
  ASSERT_TRUE(hash.ok());
  EXPECT_EQ(hash->rfind("$argon2id$", 0), 0u) << *hash;
  EXPECT_TRUE(VerifyPassword("correct horse battery", *hash));
  EXPECT_FALSE(VerifyPassword("correct horse batterY", *hash));
  EXPECT_FALSE(VerifyPassword("", *hash));
  EXPECT_FALSE(VerifyPassword("correct horse battery", "not a hash"));
}

TEST(HashPassword, SaltsEachHash) {
  const auto options = PasswordHashOptions::Minimum();
  EXPECT_NE(HashPassword("same password", options).value(),
            HashPassword("same password", options).value());
}

TEST(HashPassword, DetectsChangedCost) {
  const auto minimum = PasswordHashOptions::Minimum();
  const std::string hash = HashPassword("some password", minimum).value();
  EXPECT_FALSE(NeedsRehash(hash, minimum));
  PasswordHashOptions more = minimum;
  more.ops_limit += 1;
  EXPECT_TRUE(NeedsRehash(hash, more));
}

TEST(PasswordHashOptions, RejectsOutOfRangeLimits) {
  PasswordHashOptions o;
  EXPECT_TRUE(o.Validate().ok());
  o.ops_limit = 0;
  EXPECT_FALSE(o.Validate().ok());
  o = PasswordHashOptions{};
  o.mem_limit = 1024;
  EXPECT_FALSE(o.Validate().ok());
  EXPECT_FALSE(HashPassword("whatever123", o).ok());
}

TEST(ValidateUserName, AcceptsUnicodeRejectsBadNames) {
  EXPECT_TRUE(ValidateUserName("ann").ok());
  EXPECT_TRUE(ValidateUserName("Dr. Zoë Ng-李").ok());
  EXPECT_FALSE(ValidateUserName("").ok());
  EXPECT_FALSE(ValidateUserName(std::string(65, 'a')).ok());
  EXPECT_TRUE(ValidateUserName(std::string(64, 'a')).ok());
  EXPECT_FALSE(ValidateUserName(" ann").ok());
  EXPECT_FALSE(ValidateUserName("ann\n").ok());
  EXPECT_FALSE(ValidateUserName("a\xff").ok());
  EXPECT_NE(ValidateUserName("").error().message.find("empty"), std::string::npos);
}

TEST(ValidatePassword, FollowsTheNistRules) {
  EXPECT_TRUE(ValidatePassword("tibia-fibula-42", "ann").ok());
  EXPECT_TRUE(ValidatePassword("ünïcödé pass", "ann").ok());
  EXPECT_NE(ValidatePassword("short", "ann").error().message.find("too short"), std::string::npos);
  EXPECT_NE(ValidatePassword("Password123", "ann").error().message.find("too common"),
            std::string::npos);
  EXPECT_FALSE(ValidatePassword("aaaaaaaaaa", "ann").ok());
  EXPECT_FALSE(ValidatePassword("abcdefghij", "ann").ok());
  EXPECT_FALSE(ValidatePassword("98765432", "ann").ok());
  EXPECT_FALSE(ValidatePassword("my-name-is-Annabel", "annabel").ok());
  EXPECT_FALSE(ValidatePassword(std::string(257, 'x') + "y", "ann").ok());
  EXPECT_FALSE(ValidatePassword("bad\xc3utf8 password", "ann").ok());
}

TEST(Utf8Length, CountsCodePointsAndRejectsInvalid) {
  EXPECT_EQ(Utf8Length("abc"), 3);
  EXPECT_EQ(Utf8Length("Zoë"), 3);
  EXPECT_EQ(Utf8Length("李"), 1);
  EXPECT_EQ(Utf8Length("\xF0\x9F\x98\x80"), 1);  // U+1F600
  EXPECT_EQ(Utf8Length("\xC0\xAF"), -1);         // overlong '/'
  EXPECT_EQ(Utf8Length("\xED\xA0\x80"), -1);     // surrogate
  EXPECT_EQ(Utf8Length("\xE2\x82"), -1);         // truncated
}

TEST(NewToken, IsRandomHexOf32Bytes) {
  std::set<std::string> seen;
  for (int i = 0; i < 100; ++i) {
    const std::string t = NewToken();
    ASSERT_EQ(t.size(), 64u);
    ASSERT_EQ(t.find_first_not_of("0123456789abcdef"), std::string::npos);
    seen.insert(t);
  }
  EXPECT_EQ(seen.size(), 100u);
}

TEST(TokenHash, IsSha256Hex) {
  // SHA-256("abc"), FIPS 180-2 appendix B.1.
  EXPECT_EQ(TokenHash("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
}

}  // namespace
}  // namespace station::server::sessions
