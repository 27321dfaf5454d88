// Tests of instructor accounts, tokens and the login rate limiter.
#include "server/sessions/accounts.h"

#include <gtest/gtest.h>

#include "server/sessions/sqlite_session_store.h"
#include "server/sessions/test_util.h"

namespace station::server::sessions {
namespace {

constexpr int64_t kSecond = 1'000'000;

class AccountsTest : public ::testing::Test {
 protected:
  AccountsTest() {
    store_ = std::move(SqliteSessionStore::Open(dir_ / "station.db")).value();
    AccountsOptions options;
    options.hash = PasswordHashOptions::Minimum();
    options.token_lifetime_us = 3600 * kSecond;
    accounts_ = std::make_unique<Accounts>(*store_, options, [this] { return now_us_; });
  }
  testing::TempDir dir_;
  int64_t now_us_ = 1'765'000'000 * kSecond;
  std::unique_ptr<SqliteSessionStore> store_;
  std::unique_ptr<Accounts> accounts_;
};

TEST_F(AccountsTest, CreatesInstructorWithArgon2idHash) {
  auto id = accounts_->CreateInstructor("ann", "tibia-fibula-42");
  ASSERT_TRUE(id.ok()) << id.error().message;
  auto stored = store_->FindInstructor("ann").value();
  ASSERT_TRUE(stored.has_value());
  EXPECT_EQ(stored->password_hash.rfind("$argon2id$", 0), 0u);
  EXPECT_EQ(stored->password_hash.find("tibia"), std::string::npos);
}

TEST_F(AccountsTest, RejectsBadNamesWeakPasswordsAndDuplicates) {
  EXPECT_NE(accounts_->CreateInstructor("", "tibia-fibula-42").error().message.find("empty"),
            std::string::npos);
  EXPECT_FALSE(accounts_->CreateInstructor(std::string(100, 'a'), "tibia-fibula-42").ok());
  EXPECT_NE(accounts_->CreateInstructor("ann", "1234").error().message.find("too short"),
            std::string::npos);
  ASSERT_TRUE(accounts_->CreateInstructor("ann", "tibia-fibula-42").ok());
  EXPECT_NE(accounts_->CreateInstructor("ann", "another-good-one").error().message.find("exists"),
            std::string::npos);
}

TEST_F(AccountsTest, LoginGivesTokenThatAuthenticatesUntilExpiry) {
  ASSERT_TRUE(accounts_->CreateInstructor("ann", "tibia-fibula-42").ok());
  auto login = accounts_->Login("ann", "tibia-fibula-42", "127.0.0.1");
  ASSERT_EQ(login.kind, LoginResult::Kind::kOk) << login.message;
  EXPECT_EQ(login.token.token.size(), 64u);
  EXPECT_EQ(login.token.expires_us, now_us_ + 3600 * kSecond);
  // Only the hash is stored.
  EXPECT_FALSE(store_->FindToken(login.token.token).value().has_value());
  EXPECT_TRUE(store_->FindToken(TokenHash(login.token.token)).value().has_value());

  auto who = accounts_->Authenticate(login.token.token);
  ASSERT_TRUE(who.ok()) << who.error().message;
  EXPECT_EQ(who->name, "ann");
  now_us_ += 3600 * kSecond - 1;
  EXPECT_TRUE(accounts_->Authenticate(login.token.token).ok());
  now_us_ += 1;
  auto expired = accounts_->Authenticate(login.token.token);
  ASSERT_FALSE(expired.ok());
  EXPECT_NE(expired.error().message.find("expired"), std::string::npos);
}

TEST_F(AccountsTest, RejectsWrongPasswordsUnknownUsersAndForgedTokens) {
  ASSERT_TRUE(accounts_->CreateInstructor("ann", "tibia-fibula-42").ok());
  EXPECT_EQ(accounts_->Login("ann", "tibia-fibula-43", "a").kind,
            LoginResult::Kind::kBadCredentials);
  const auto unknown = accounts_->Login("bob", "tibia-fibula-42", "a");
  EXPECT_EQ(unknown.kind, LoginResult::Kind::kBadCredentials);
  EXPECT_EQ(unknown.message, "wrong user name or password");  // no hint which one
  EXPECT_FALSE(accounts_->Authenticate("").ok());
  EXPECT_FALSE(accounts_->Authenticate(std::string(64, 'a')).ok());
  EXPECT_FALSE(accounts_->Authenticate("not-hex").ok());
}

// Failures lock the (name, address) pair and the address, never the name
// everywhere: a guesser cannot lock an instructor out from the station.
TEST_F(AccountsTest, RateLimitsPerUserAndAddressAndPerAddress) {
  ASSERT_TRUE(accounts_->CreateInstructor("ann", "tibia-fibula-42").ok());
  for (int i = 0; i < 5; ++i) {
    EXPECT_EQ(accounts_->Login("ann", "wrong-password", "10.0.0.1").kind,
              LoginResult::Kind::kBadCredentials);
    now_us_ += kSecond;
  }
  // Locked now from that address, even with the right password.
  auto locked = accounts_->Login("ann", "tibia-fibula-42", "10.0.0.1");
  ASSERT_EQ(locked.kind, LoginResult::Kind::kRateLimited);
  EXPECT_EQ(locked.retry_after_s, 55);  // first failure + 60 s
  // The address that failed is locked for other names too.
  EXPECT_EQ(accounts_->Login("bob", "x", "10.0.0.1").kind, LoginResult::Kind::kRateLimited);
  // From another address the instructor logs in.
  EXPECT_EQ(accounts_->Login("ann", "tibia-fibula-42", "10.0.0.2").kind, LoginResult::Kind::kOk);
  // After the window the right password works from the first address again.
  now_us_ += 56 * kSecond;
  EXPECT_EQ(accounts_->Login("ann", "tibia-fibula-42", "10.0.0.1").kind, LoginResult::Kind::kOk);
}

// A name that cannot be an account's fails at once and is no limiter key:
// a flood of megabyte names takes no memory.
TEST_F(AccountsTest, FailsInvalidNamesWithoutKeyingTheLimiterOnThem) {
  ASSERT_TRUE(accounts_->CreateInstructor("ann", "tibia-fibula-42").ok());
  const auto bad = accounts_->Login(std::string(1 << 20, 'x'), "whatever-password", "10.0.0.3");
  EXPECT_EQ(bad.kind, LoginResult::Kind::kBadCredentials);
  EXPECT_EQ(accounts_->Login("an\nn", "tibia-fibula-42", "10.0.0.3").kind,
            LoginResult::Kind::kBadCredentials);
  // They still count against the address.
  for (int i = 0; i < 3; ++i) (void)accounts_->Login(" ann", "p", "10.0.0.3");
  EXPECT_EQ(accounts_->Login("ann", "tibia-fibula-42", "10.0.0.3").kind,
            LoginResult::Kind::kRateLimited);
}

// Many addresses guessing: past the global count every login waits its
// turn (one a second), and the right password still gets in.
TEST_F(AccountsTest, SlowsEveryoneDownUnderAGlobalFlood) {
  AccountsOptions options;
  options.hash = PasswordHashOptions::Minimum();
  options.rate_limit.global_max_failures = 3;
  Accounts accounts(*store_, options, [this] { return now_us_; });
  ASSERT_TRUE(accounts.CreateInstructor("ann", "tibia-fibula-42").ok());
  for (int i = 0; i < 3; ++i)
    (void)accounts.Login("ann", "wrong-password", "10.1.0." + std::to_string(i));
  EXPECT_EQ(accounts.Login("ann", "wrong-password", "10.2.0.1").kind,
            LoginResult::Kind::kBadCredentials);  // the interval's one attempt
  const auto slowed = accounts.Login("ann", "tibia-fibula-42", "10.3.0.1");
  EXPECT_EQ(slowed.kind, LoginResult::Kind::kRateLimited);
  EXPECT_EQ(slowed.retry_after_s, 1);
  now_us_ += kSecond;
  EXPECT_EQ(accounts.Login("ann", "tibia-fibula-42", "10.3.0.1").kind, LoginResult::Kind::kOk);
  // Once the failures age out of the window, no slow-down.
  now_us_ += 61 * kSecond;
  EXPECT_EQ(accounts.Login("ann", "tibia-fibula-42", "10.3.0.1").kind, LoginResult::Kind::kOk);
  EXPECT_EQ(accounts.Login("ann", "tibia-fibula-42", "10.3.0.1").kind, LoginResult::Kind::kOk);
}

TEST_F(AccountsTest, RehashesOnLoginWhenCostChanged) {
  ASSERT_TRUE(accounts_->CreateInstructor("ann", "tibia-fibula-42").ok());
  const std::string before = store_->FindInstructor("ann").value()->password_hash;
  AccountsOptions stronger;
  stronger.hash = PasswordHashOptions::Minimum();
  stronger.hash.ops_limit += 1;
  Accounts upgraded(*store_, stronger, [this] { return now_us_; });
  ASSERT_EQ(upgraded.Login("ann", "tibia-fibula-42", "a").kind, LoginResult::Kind::kOk);
  const std::string after = store_->FindInstructor("ann").value()->password_hash;
  EXPECT_NE(before, after);
  EXPECT_FALSE(NeedsRehash(after, stronger.hash));
  EXPECT_EQ(upgraded.Login("ann", "tibia-fibula-42", "a").kind, LoginResult::Kind::kOk);
}

TEST(LoginRateLimiter, SlidingWindow) {
  LoginRateLimiter limiter({3, 10 * kSecond, 100});
  EXPECT_EQ(limiter.RetryAfterS("k", 0), 0);
  limiter.RecordFailure("k", 0);
  limiter.RecordFailure("k", 2 * kSecond);
  EXPECT_EQ(limiter.RetryAfterS("k", 3 * kSecond), 0);
  limiter.RecordFailure("k", 4 * kSecond);
  EXPECT_EQ(limiter.RetryAfterS("k", 4 * kSecond), 6);
  EXPECT_EQ(limiter.RetryAfterS("k", 10 * kSecond), 0);  // the first aged out
  limiter.Reset("k");
  limiter.RecordFailure("k", 11 * kSecond);
  EXPECT_EQ(limiter.RetryAfterS("k", 11 * kSecond), 0);
}

TEST(LoginRateLimiter, BoundsMemory) {
  LoginRateLimiter limiter({1, 10 * kSecond, 4});
  for (int i = 0; i < 100; ++i) limiter.RecordFailure("k" + std::to_string(i), i);
  // The newest keys are remembered; the oldest were evicted.
  EXPECT_GT(limiter.RetryAfterS("k99", 100), 0);
  EXPECT_EQ(limiter.RetryAfterS("k0", 100), 0);
}

TEST(RateLimiterOptions, Validates) {
  EXPECT_TRUE(RateLimiterOptions{}.Validate().ok());
  EXPECT_FALSE((RateLimiterOptions{0, 1, 1}).Validate().ok());
  EXPECT_FALSE((RateLimiterOptions{1, 0, 1}).Validate().ok());
  EXPECT_FALSE((RateLimiterOptions{1, 1, 0}).Validate().ok());
  EXPECT_FALSE((RateLimiterOptions{1, 1, 1, 0}).Validate().ok());
  EXPECT_FALSE((RateLimiterOptions{1, 1, 1, 1, 0}).Validate().ok());
}

}  // namespace
}  // namespace station::server::sessions
