// Argon2id hashing, account rules and tokens.
#include "server/sessions/password.h"

#include <sodium.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <string>

namespace station::server::sessions {
namespace {

std::string Hex(const unsigned char* bytes, size_t n) {
  std::string out(2 * n + 1, '\0');
  sodium_bin2hex(out.data(), out.size(), bytes, n);
  out.pop_back();
  return out;
}

std::string Lower(std::string_view s) {
  std::string out(s);
  std::transform(out.begin(), out.end(), out.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return out;
}

// The most common passwords of breach corpora that are 8+ characters long
// (the shorter ones fail the length rule anyway).
constexpr std::array<std::string_view, 24> kCommonPasswords = {
    "password",   "password1", "password123", "12345678", "123456789", "1234567890",
    "qwertyuiop", "qwerty123", "iloveyou",    "sunshine", "princess",  "football",
    "baseball",   "welcome1",  "abc12345",    "11111111", "00000000",  "trustno1",
    "letmein1",   "passw0rd",  "superman",    "starwars", "changeme",  "administrator"};

bool IsSequential(std::string_view s) {
  if (s.size() < 2) return false;
  const int step = static_cast<unsigned char>(s[1]) - static_cast<unsigned char>(s[0]);
  if (step != 1 && step != -1) return false;
  for (size_t i = 2; i < s.size(); ++i) {
    if (static_cast<unsigned char>(s[i]) - static_cast<unsigned char>(s[i - 1]) != step)
      return false;
  }
  return true;
}

}  // namespace

PasswordHashOptions PasswordHashOptions::Minimum() {
  return PasswordHashOptions{crypto_pwhash_OPSLIMIT_MIN, crypto_pwhash_MEMLIMIT_MIN};
}

core::Status PasswordHashOptions::Validate() const {
  if (ops_limit < crypto_pwhash_OPSLIMIT_MIN || ops_limit > crypto_pwhash_OPSLIMIT_MAX) {
    return core::Fail("password hash: ops_limit out of range");
  }
  if (mem_limit < crypto_pwhash_MEMLIMIT_MIN || mem_limit > (size_t{1} << 32)) {
    return core::Fail("password hash: mem_limit out of range (8 KiB .. 4 GiB)");
  }
  return core::OkStatus();
}

bool InitSodium() {
  static const bool ok = sodium_init() >= 0;
  return ok;
}

core::Result<std::string> HashPassword(std::string_view password,
                                       const PasswordHashOptions& options) {
  STATION_RETURN_IF_ERROR(options.Validate());
  if (!InitSodium()) return core::Fail("password hash: libsodium failed to initialise");
  char out[crypto_pwhash_STRBYTES];
  if (crypto_pwhash_str_alg(out, password.data(), password.size(), options.ops_limit,
                            options.mem_limit, crypto_pwhash_ALG_ARGON2ID13) != 0) {
    return core::Fail("password hash: out of memory");
  }
  return std::string(out);
}

bool VerifyPassword(std::string_view password, const std::string& hash) {
  if (!InitSodium()) return false;
  return crypto_pwhash_str_verify(hash.c_str(), password.data(), password.size()) == 0;
}

bool NeedsRehash(const std::string& hash, const PasswordHashOptions& options) {
  return crypto_pwhash_str_needs_rehash(hash.c_str(), options.ops_limit, options.mem_limit) != 0;
}

int64_t Utf8Length(std::string_view text) {
  int64_t count = 0;
  size_t i = 0;
  while (i < text.size()) {
    const auto c = static_cast<unsigned char>(text[i]);
    size_t len = 0;
    uint32_t cp = 0;
    if (c < 0x80) {
      len = 1;
      cp = c;
    } else if ((c & 0xE0) == 0xC0) {
      len = 2;
      cp = c & 0x1Fu;
    } else if ((c & 0xF0) == 0xE0) {
      len = 3;
      cp = c & 0x0Fu;
    } else if ((c & 0xF8) == 0xF0) {
      len = 4;
      cp = c & 0x07u;
    } else {
      return -1;
    }
    if (i + len > text.size()) return -1;
    for (size_t k = 1; k < len; ++k) {
      const auto cc = static_cast<unsigned char>(text[i + k]);
      if ((cc & 0xC0) != 0x80) return -1;
      cp = (cp << 6) | (cc & 0x3Fu);
    }
    // Overlong encodings, surrogates and values past U+10FFFF are invalid.
    static constexpr uint32_t kMinForLength[5] = {0, 0, 0x80, 0x800, 0x10000};
    if (cp < kMinForLength[len] || cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF)) return -1;
    i += len;
    ++count;
  }
  return count;
}

core::Status ValidateUserName(std::string_view name) {
  if (name.empty()) return core::Fail("user name is empty");
  const int64_t length = Utf8Length(name);
  if (length < 0) return core::Fail("user name is not valid UTF-8");
  if (length > 64) return core::Fail("user name is longer than 64 characters");
  for (char ch : name) {
    const auto c = static_cast<unsigned char>(ch);
    if (c < 0x20 || c == 0x7F) return core::Fail("user name contains a control character");
  }
  if (name.front() == ' ' || name.back() == ' ') {
    return core::Fail("user name starts or ends with a space");
  }
  return core::OkStatus();
}

core::Status ValidatePassword(std::string_view password, std::string_view user_name) {
  const int64_t length = Utf8Length(password);
  if (length < 0) return core::Fail("password is not valid UTF-8");
  if (length < 8) return core::Fail("password is too short: use at least 8 characters");
  if (password.size() > 256) return core::Fail("password is longer than 256 bytes");
  const std::string lower = Lower(password);
  if (std::find(kCommonPasswords.begin(), kCommonPasswords.end(), lower) !=
      kCommonPasswords.end()) {
    return core::Fail("password is too common: choose another");
  }
  if (std::all_of(password.begin(), password.end(), [&](char c) { return c == password[0]; }) ||
      IsSequential(password)) {
    return core::Fail("password is too easy to guess (one repeated character or a sequence)");
  }
  if (!user_name.empty() && lower.find(Lower(user_name)) != std::string::npos) {
    return core::Fail("password must not contain the user name");
  }
  return core::OkStatus();
}

std::string NewToken() {
  STATION_CHECK(InitSodium(), "libsodium failed to initialise");
  unsigned char bytes[32];
  randombytes_buf(bytes, sizeof bytes);
  return Hex(bytes, sizeof bytes);
}

std::string TokenHash(std::string_view token) {
  unsigned char digest[crypto_hash_sha256_BYTES];
  crypto_hash_sha256(digest, reinterpret_cast<const unsigned char*>(token.data()), token.size());
  return Hex(digest, sizeof digest);
}

}  // namespace station::server::sessions
