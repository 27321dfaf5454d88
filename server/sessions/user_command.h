// `station-server user add|list|remove|passwd` and `station-server backup`:
// instructor accounts and copies of the record, from the command line
// (spec sections 5 and 6). Each takes the store as the server does
// (--database, --data).
#pragma once

#include <filesystem>
#include <iosfwd>
#include <string>

#include "server/sessions/password.h"
#include "server/sessions/store_factory.h"

namespace station::server::sessions {

// Reads one line from `in` (a trailing CR is dropped, so CRLF input works),
// creates the instructor in the store and reports on `out` / `err`. Returns
// the process exit code: 0 on success, 1 on any error (one line on `err`,
// nothing created). `admin` (`--admin`) makes the account an admin; the
// first account of a store is one anyway.
int RunUserAdd(const std::string& name, const StoreLocation& where, std::istream& in,
               std::ostream& out, std::ostream& err,
               const PasswordHashOptions& hash = PasswordHashOptions{}, bool admin = false);
// The same in `data_dir`/station.db.
int RunUserAdd(const std::string& name, const std::filesystem::path& data_dir, std::istream& in,
               std::ostream& out, std::ostream& err,
               const PasswordHashOptions& hash = PasswordHashOptions{});

// One line per instructor: name, creation time (UTC, ISO 8601) and, for an
// admin, a third column "admin".
int RunUserList(const StoreLocation& where, std::ostream& out, std::ostream& err);
// Removes the account and its logins; its sessions stay, with its name.
// Refused for the last admin.
int RunUserRemove(const std::string& name, const StoreLocation& where, std::ostream& out,
                  std::ostream& err);
// A new password, one line from `in`, with the same policy as `user add`;
// the instructor's existing logins stay valid until they expire.
int RunUserPasswd(const std::string& name, const StoreLocation& where, std::istream& in,
                  std::ostream& out, std::ostream& err,
                  const PasswordHashOptions& hash = PasswordHashOptions{});

// `station-server backup FILE`: SQLite's online backup of the station's
// database into FILE (safe while the server runs). With PostgreSQL it
// fails, naming pg_dump as the tool (docs/scaling.md).
int RunBackup(const std::filesystem::path& target, const StoreLocation& where, std::ostream& out,
              std::ostream& err);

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
