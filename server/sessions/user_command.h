// `station-server user add NAME [--data DIR]`: creates an instructor account,
// reading the password as one line from standard input (spec section 5).
#pragma once

#include <filesystem>
#include <iosfwd>
#include <string>

#include "server/sessions/password.h"

namespace station::server::sessions {

// Reads one line from `in` (a trailing CR is dropped, so CRLF input works),
// creates the instructor in `data_dir`/station.db and reports on `out` /
// `err`. Returns the process exit code: 0 on success, 1 on any error (one
// line on `err`, nothing created).
int RunUserAdd(const std::string& name, const std::filesystem::path& data_dir, std::istream& in,
               std::ostream& out, std::ostream& err,
               const PasswordHashOptions& hash = PasswordHashOptions{});

// Turns terminal echo off on standard input while alive, when it is a
// terminal (so a typed password is not shown); no effect on pipes.
class ScopedNoEcho {
 public:
  ScopedNoEcho();
  ~ScopedNoEcho();
  ScopedNoEcho(const ScopedNoEcho&) = delete;
  ScopedNoEcho& operator=(const ScopedNoEcho&) = delete;
  bool active() const { return active_; }

 private:
  bool active_ = false;
  unsigned int saved_lflag_ = 0;
};

}  // namespace station::server::sessions
