// Instructor accounts: creation with a password policy, login that hands out
// an expiring token, token authentication, and a login rate limiter.
#pragma once

#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "core/io/clock.h"
#include "core/result.h"
#include "server/sessions/password.h"
#include "server/sessions/session_store.h"

namespace station::server::sessions {

// Wall-clock microseconds since the Unix epoch (core::SystemNowUs; tests
// inject their own).
using Clock = std::function<int64_t()>;

struct RateLimiterOptions {
  int max_failures = 5;            // failures within the window before refusal
  int64_t window_us = 60'000'000;  // one minute
  size_t max_keys = 10'000;        // memory bound: oldest keys are forgotten first
  // Failures from everyone within the window beyond which the server slows
  // every login down to one attempt per `global_interval_us` (a guess from
  // many addresses): slower for all, locked for none.
  int global_max_failures = 50;
  int64_t global_interval_us = 1'000'000;
  core::Status Validate() const;
};

// Sliding-window failure counter per key ("user:NAME@IP", "addr:IP"), and
// the server-wide slow-down. Thread-safe.
class LoginRateLimiter {
 public:
  explicit LoginRateLimiter(RateLimiterOptions options = {}) : options_(options) {}
  // Seconds until `key` may try again (0: it may try now).
  int64_t RetryAfterS(const std::string& key, int64_t now_us);
  void RecordFailure(const std::string& key, int64_t now_us);
  void Reset(const std::string& key);
  // One failed login, for the server-wide count.
  void RecordGlobalFailure(int64_t now_us);
  // The server-wide gate, asked once per login attempt: 0 lets it through
  // (and, while slowed down, starts the next interval), else seconds to wait.
  int64_t GlobalRetryAfterS(int64_t now_us);

 private:
  void Prune(std::deque<int64_t>& failures, int64_t now_us) const;
  RateLimiterOptions options_;
  std::mutex mutex_;
  std::map<std::string, std::deque<int64_t>> failures_;
  std::deque<int64_t> global_failures_;  // every failure within the window
  int64_t last_slowed_attempt_us_ = INT64_MIN;
};

struct AccountsOptions {
  PasswordHashOptions hash;
  int64_t token_lifetime_us = int64_t{12} * 3600 * 1'000'000;  // 12 h
  RateLimiterOptions rate_limit;
  core::Status Validate() const;
};

struct LoginToken {
  std::string token;
  int64_t expires_us = 0;
};

struct LoginResult {
  enum class Kind { kOk, kBadCredentials, kRateLimited, kError };
  Kind kind = Kind::kError;
  LoginToken token;           // kOk
  int64_t retry_after_s = 0;  // kRateLimited
  std::string message;        // why, for everything but kOk
};

// Thread-safe. Login is slow on purpose (Argon2id); call it off I/O threads.
class Accounts {
 public:
  Accounts(SessionStore& store, AccountsOptions options = {}, Clock clock = core::SystemNowUs);

  // Fails for an invalid name, a weak password or a name already taken.
  // The first account is an admin whatever `admin` says.
  core::Result<int64_t> CreateInstructor(const std::string& name, const std::string& password,
                                         bool admin = false);
  // A new password (same policy) for a live account; its existing logins
  // end, so a reset locks out whoever knew the old one.
  core::Status SetPassword(int64_t instructor_id, const std::string& password);
  // Live accounts in name order.
  core::Result<std::vector<Instructor>> List();
  // Removes the account and its logins (Conflict for the last admin).
  core::Status Remove(int64_t instructor_id);
  // `remote` identifies the client (its address) for the rate limiter:
  // failures count per (name, address) and per address, so a guesser
  // cannot lock an instructor out from other addresses; a name that is not
  // a valid user name fails without becoming a limiter key.
  LoginResult Login(const std::string& name, const std::string& password,
                    const std::string& remote);
  // The instructor a token belongs to; error when unknown or expired.
  core::Result<Instructor> Authenticate(const std::string& token);
  // Revokes `token` (POST /api/logout): Authenticate refuses it from now on.
  // Error when it is no valid token (unknown, expired) or the store fails.
  core::Status Logout(const std::string& token);

 private:
  SessionStore& store_;
  AccountsOptions options_;
  Clock clock_;
  LoginRateLimiter limiter_;
  std::string dummy_hash_;  // verified for unknown names, so timing does not reveal them
};

}  // namespace station::server::sessions
