// Password hashing (Argon2id through libsodium), password and name rules for
// instructor accounts, and random login tokens with their stored hash.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "core/result.h"

namespace station::server::sessions {

// Argon2id cost. The defaults are libsodium's "interactive" limits (2 passes,
// 64 MiB: about 0.1 s per login on a desktop CPU); tests use Minimum().
struct PasswordHashOptions {
  uint64_t ops_limit = 2;                // crypto_pwhash_OPSLIMIT_INTERACTIVE
  size_t mem_limit = size_t{64} << 20;   // crypto_pwhash_MEMLIMIT_INTERACTIVE
  static PasswordHashOptions Minimum();  // libsodium's lowest allowed cost
  core::Status Validate() const;
};

// Initialises libsodium once (thread-safe); false if it cannot.
bool InitSodium();

// An encoded Argon2id hash string (algorithm, cost and salt included), as
// crypto_pwhash_str writes it. Error if memory cannot be allocated.
core::Result<std::string> HashPassword(std::string_view password,
                                       const PasswordHashOptions& options);
// Constant-time check of `password` against an encoded hash.
bool VerifyPassword(std::string_view password, const std::string& hash);
// True when `hash` was made with other limits than `options` (rehash on login).
bool NeedsRehash(const std::string& hash, const PasswordHashOptions& options);

// Instructor names: 1-64 characters of valid UTF-8, no control characters,
// no leading or trailing space.
core::Status ValidateUserName(std::string_view name);
// Passwords, after NIST SP 800-63B section 5.1.1.2: at least 8 characters,
// at most 256 bytes, not a commonly used password, not the user name, not one
// repeated character or a run like "12345678"; no composition rules.
core::Status ValidatePassword(std::string_view password, std::string_view user_name);

// Number of Unicode code points in `text`, or -1 when it is not valid UTF-8
// (overlong forms and surrogates are invalid).
int64_t Utf8Length(std::string_view text);

// 32 random bytes as 64 lower-case hex digits.
std::string NewToken();
// Hex SHA-256 of a token: what the store keeps.
std::string TokenHash(std::string_view token);

}  // namespace station::server::sessions
