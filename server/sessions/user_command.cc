// The `user add` subcommand of station-server.
#include "server/sessions/user_command.h"

#include <termios.h>
#include <unistd.h>

#include <istream>
#include <ostream>

#include "server/sessions/accounts.h"
#include "server/sessions/sqlite_session_store.h"

namespace station::server::sessions {

int RunUserAdd(const std::string& name, const std::filesystem::path& data_dir, std::istream& in,
               std::ostream& out, std::ostream& err, const PasswordHashOptions& hash) {
  // Check the name before asking for a password, so a typo fails at once.
  if (auto valid = ValidateUserName(name); !valid.ok()) {
    err << "station-server: " << valid.error().message << "\n";
    return 1;
  }
  std::string password;
  if (!std::getline(in, password)) {
    err << "station-server: no password on standard input (give it as one line)\n";
    return 1;
  }
  if (!password.empty() && password.back() == '\r') password.pop_back();
  if (auto valid = ValidatePassword(password, name); !valid.ok()) {
    err << "station-server: " << valid.error().message << "\n";
    return 1;
  }
  auto store = SqliteSessionStore::Open(SqliteSessionStore::DefaultPath(data_dir));
  if (!store.ok()) {
    err << "station-server: " << store.error().message << "\n";
    return 1;
  }
  AccountsOptions options;
  options.hash = hash;
  Accounts accounts(**store, options);
  auto id = accounts.CreateInstructor(name, password);
  if (!id.ok()) {
    err << "station-server: " << id.error().message << "\n";
    return 1;
  }
  out << "instructor '" << name << "' created in "
      << SqliteSessionStore::DefaultPath(data_dir).string() << "\n";
  return 0;
}

ScopedNoEcho::ScopedNoEcho() {
  termios t{};
  if (::isatty(STDIN_FILENO) && ::tcgetattr(STDIN_FILENO, &t) == 0) {
    saved_lflag_ = t.c_lflag;
    t.c_lflag &= ~static_cast<tcflag_t>(ECHO);
    active_ = ::tcsetattr(STDIN_FILENO, TCSANOW, &t) == 0;
  }
}

ScopedNoEcho::~ScopedNoEcho() {
  termios t{};
  if (active_ && ::tcgetattr(STDIN_FILENO, &t) == 0) {
    t.c_lflag = saved_lflag_;
    ::tcsetattr(STDIN_FILENO, TCSANOW, &t);
  }
}

}  // namespace station::server::sessions
