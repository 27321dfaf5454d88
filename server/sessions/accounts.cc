// Instructor accounts, tokens and the login rate limiter.
#include "server/sessions/accounts.h"

#include <algorithm>
#include <utility>

#include "core/check.h"

namespace station::server::sessions {

core::Status RateLimiterOptions::Validate() const {
  if (max_failures < 1) return core::Fail("rate limit: max_failures must be >= 1");
  if (window_us <= 0) return core::Fail("rate limit: window must be positive");
  if (max_keys < 1) return core::Fail("rate limit: max_keys must be >= 1");
  if (global_max_failures < 1 || global_interval_us <= 0)
    return core::Fail("rate limit: global_max_failures and global_interval_us must be positive");
  return core::OkStatus();
}

void LoginRateLimiter::Prune(std::deque<int64_t>& failures, int64_t now_us) const {
  while (!failures.empty() && failures.front() <= now_us - options_.window_us) failures.pop_front();
}

int64_t LoginRateLimiter::RetryAfterS(const std::string& key, int64_t now_us) {
  std::lock_guard lock(mutex_);
  auto it = failures_.find(key);
  if (it == failures_.end()) return 0;
  Prune(it->second, now_us);
  if (static_cast<int>(it->second.size()) < options_.max_failures) return 0;
  // Allowed again once enough of the window's failures have aged out.
  const int64_t free_at =
      it->second[it->second.size() - static_cast<size_t>(options_.max_failures)] +
      options_.window_us;
  return std::max<int64_t>(1, (free_at - now_us + 999'999) / 1'000'000);
}

int64_t LoginRateLimiter::GlobalRetryAfterS(int64_t now_us) {
  std::lock_guard lock(mutex_);
  Prune(global_failures_, now_us);
  if (static_cast<int>(global_failures_.size()) < options_.global_max_failures) return 0;
  const int64_t next_us = last_slowed_attempt_us_ == INT64_MIN
                              ? now_us
                              : last_slowed_attempt_us_ + options_.global_interval_us;
  if (now_us >= next_us) {
    last_slowed_attempt_us_ = now_us;
    return 0;
  }
  return std::max<int64_t>(1, (next_us - now_us + 999'999) / 1'000'000);
}

void LoginRateLimiter::RecordGlobalFailure(int64_t now_us) {
  std::lock_guard lock(mutex_);
  // Bounded: pruned to the window and to the count that decides.
  Prune(global_failures_, now_us);
  global_failures_.push_back(now_us);
  while (static_cast<int>(global_failures_.size()) > options_.global_max_failures)
    global_failures_.pop_front();
}

void LoginRateLimiter::RecordFailure(const std::string& key, int64_t now_us) {
  std::lock_guard lock(mutex_);
  if (failures_.size() >= options_.max_keys && !failures_.contains(key)) {
    // Bounded memory under a flood of names or addresses: drop stale keys,
    // then (if still full) the key whose last failure is oldest.
    for (auto it = failures_.begin(); it != failures_.end();) {
      Prune(it->second, now_us);
      it = it->second.empty() ? failures_.erase(it) : std::next(it);
    }
    if (failures_.size() >= options_.max_keys) {
      auto oldest = std::min_element(failures_.begin(), failures_.end(), [](auto& a, auto& b) {
        return a.second.back() < b.second.back();
      });
      failures_.erase(oldest);
    }
  }
  auto& list = failures_[key];
  Prune(list, now_us);
  list.push_back(now_us);
  // Only the last max_failures matter for the decision.
  while (static_cast<int>(list.size()) > options_.max_failures) list.pop_front();
}

void LoginRateLimiter::Reset(const std::string& key) {
  std::lock_guard lock(mutex_);
  failures_.erase(key);
}

core::Status AccountsOptions::Validate() const {
  STATION_RETURN_IF_ERROR(hash.Validate());
  STATION_RETURN_IF_ERROR(rate_limit.Validate());
  if (token_lifetime_us <= 0) return core::Fail("token lifetime must be positive");
  return core::OkStatus();
}

Accounts::Accounts(SessionStore& store, AccountsOptions options, Clock clock)
    : store_(store),
      options_(std::move(options)),
      clock_(std::move(clock)),
      limiter_(options_.rate_limit) {
  const auto valid = options_.Validate();
  STATION_CHECK(valid.ok(), valid.ok() ? "" : valid.error().message);
  auto dummy = HashPassword("not a password of anyone", options_.hash);
  STATION_CHECK(dummy.ok(), dummy.ok() ? "" : dummy.error().message);
  dummy_hash_ = std::move(dummy).value();
}

core::Result<int64_t> Accounts::CreateInstructor(const std::string& name,
                                                 const std::string& password, bool admin) {
  STATION_RETURN_IF_ERROR(ValidateUserName(name));
  STATION_RETURN_IF_ERROR(ValidatePassword(password, name));
  auto hash = HashPassword(password, options_.hash);
  if (!hash.ok()) return hash.error();
  auto id = store_.AddInstructor(name, *hash, clock_(), admin);
  if (!id.ok() && id.error().message.find("already exists") != std::string::npos) {
    return core::Conflict(id.error().message);
  }
  return id;
}

core::Status Accounts::SetPassword(int64_t instructor_id, const std::string& password) {
  auto who = store_.FindInstructorById(instructor_id);
  if (!who.ok()) return who.error();
  if (!*who) return core::NotFound("no instructor " + std::to_string(instructor_id));
  STATION_RETURN_IF_ERROR(ValidatePassword(password, (*who)->name));
  auto hash = HashPassword(password, options_.hash);
  if (!hash.ok()) return hash.error();
  STATION_RETURN_IF_ERROR(store_.UpdatePasswordHash(instructor_id, *hash));
  // A reset is for a password somebody else may know: their logins end.
  return store_.DeleteTokensOf(instructor_id);
}

core::Result<std::vector<Instructor>> Accounts::List() { return store_.ListInstructors(); }

core::Status Accounts::Remove(int64_t instructor_id) {
  return store_.RemoveInstructor(instructor_id, clock_());
}

LoginResult Accounts::Login(const std::string& name, const std::string& password,
                            const std::string& remote) {
  LoginResult result;
  const int64_t now = clock_();
  const std::string addr_key = "addr:" + remote;
  auto refuse = [&](int64_t wait_s) {
    result.kind = LoginResult::Kind::kRateLimited;
    result.retry_after_s = wait_s;
    result.message = "too many failed logins; try again in " + std::to_string(wait_s) + " s";
    return result;
  };
  // Refuse before hashing: a blocked client cannot make us spend Argon2 time.
  if (const int64_t wait_s =
          std::max(limiter_.RetryAfterS(addr_key, now), limiter_.GlobalRetryAfterS(now));
      wait_s > 0) {
    return refuse(wait_s);
  }
  // No account has an invalid name: fail it without hashing, and without
  // making a limiter key of whatever it holds.
  if (!ValidateUserName(name).ok()) {
    limiter_.RecordFailure(addr_key, now);
    limiter_.RecordGlobalFailure(now);
    result.kind = LoginResult::Kind::kBadCredentials;
    result.message = "wrong user name or password";
    return result;
  }
  const std::string user_key = "user:" + name + "@" + remote;
  if (const int64_t wait_s = limiter_.RetryAfterS(user_key, now); wait_s > 0) return refuse(wait_s);
  auto found = store_.FindInstructor(name);
  if (!found.ok()) {
    result.message = found.error().message;
    return result;
  }
  const bool known = found->has_value();
  const bool verified = VerifyPassword(password, known ? (*found)->password_hash : dummy_hash_);
  if (!known || !verified) {
    limiter_.RecordFailure(user_key, now);
    limiter_.RecordFailure(addr_key, now);
    limiter_.RecordGlobalFailure(now);
    result.kind = LoginResult::Kind::kBadCredentials;
    result.message = "wrong user name or password";
    return result;
  }
  limiter_.Reset(user_key);
  const Instructor& instructor = **found;
  if (NeedsRehash(instructor.password_hash, options_.hash)) {
    // The cost settings changed since the hash was made: upgrade it now that
    // we hold the plain password. A failure here is not a login failure.
    if (auto rehash = HashPassword(password, options_.hash); rehash.ok()) {
      (void)store_.UpdatePasswordHash(instructor.id, *rehash);
    }
  }
  (void)store_.DeleteExpiredTokens(now);
  TokenRecord record;
  result.token.token = NewToken();
  result.token.expires_us = now + options_.token_lifetime_us;
  record.token_hash = TokenHash(result.token.token);
  record.instructor_id = instructor.id;
  record.created_us = now;
  record.expires_us = result.token.expires_us;
  if (auto s = store_.AddToken(record); !s.ok()) {
    result.message = s.error().message;
    return result;
  }
  result.kind = LoginResult::Kind::kOk;
  return result;
}

core::Status Accounts::Logout(const std::string& token) {
  auto instructor = Authenticate(token);
  if (!instructor.ok()) return instructor.error();
  return store_.DeleteToken(TokenHash(token));
}

core::Result<Instructor> Accounts::Authenticate(const std::string& token) {
  if (token.size() != 64) return core::Fail("invalid token");
  auto record = store_.FindToken(TokenHash(token));
  if (!record.ok()) return record.error();
  if (!record->has_value()) return core::Fail("invalid token");
  if ((*record)->expires_us <= clock_()) return core::Fail("token expired; log in again");
  auto instructor = store_.FindInstructorById((*record)->instructor_id);
  if (!instructor.ok()) return instructor.error();
  if (!instructor->has_value()) return core::Fail("invalid token");
  return **instructor;
}

}  // namespace station::server::sessions
