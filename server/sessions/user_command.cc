// The `user` and `backup` subcommands of station-server.
#include "server/sessions/user_command.h"

#include <termios.h>
#include <unistd.h>

#include <ctime>
#include <istream>
#include <ostream>

#include "core/io/clock.h"
#include "server/sessions/accounts.h"
#include "server/sessions/sqlite_session_store.h"

namespace station::server::sessions {
namespace {

int Error(std::ostream& err, const std::string& message) {
  err << "station-server: " << message << "\n";
  return 1;
}

// The password: one line of `in`, checked against the policy.
core::Result<std::string> ReadPassword(const std::string& name, std::istream& in) {
  std::string password;
  if (!std::getline(in, password)) {
    return core::Fail("no password on standard input (give it as one line)");
  }
  if (!password.empty() && password.back() == '\r') password.pop_back();
  STATION_RETURN_IF_ERROR(ValidatePassword(password, name));
  return password;
}

std::string IsoTime(int64_t t_us) {
  const std::time_t t = static_cast<std::time_t>(t_us / 1000000);
  std::tm tm{};
  ::gmtime_r(&t, &tm);
  char text[32];
  std::strftime(text, sizeof text, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return text;
}

// The live instructor `name` in `store`.
core::Result<Instructor> FindByName(SessionStore& store, const std::string& name) {
  auto found = store.FindInstructor(name);
  if (!found.ok()) return found.error();
  if (!*found) return core::NotFound("no instructor '" + name + "' in " + store.Describe());
  return **found;
}

}  // namespace

int RunUserAdd(const std::string& name, const StoreLocation& where, std::istream& in,
               std::ostream& out, std::ostream& err, const PasswordHashOptions& hash, bool admin) {
  // Check the name before asking for a password, so a typo fails at once.
  if (auto valid = ValidateUserName(name); !valid.ok()) return Error(err, valid.error().message);
  auto password = ReadPassword(name, in);
  if (!password.ok()) return Error(err, password.error().message);
  auto store = OpenSessionStore(where);
  if (!store.ok()) return Error(err, store.error().message);
  AccountsOptions options;
  options.hash = hash;
  Accounts accounts(**store, options);
  auto id = accounts.CreateInstructor(name, *password, admin);
  if (!id.ok()) return Error(err, id.error().message);
  auto made = (*store)->FindInstructorById(*id);
  const bool is_admin = made.ok() && *made && (**made).admin;
  out << "instructor '" << name << "' created in " << (*store)->Describe()
      << (is_admin ? " (admin)" : "") << "\n";
  return 0;
}

int RunUserAdd(const std::string& name, const std::filesystem::path& data_dir, std::istream& in,
               std::ostream& out, std::ostream& err, const PasswordHashOptions& hash) {
  return RunUserAdd(name, StoreLocation{.data_dir = data_dir}, in, out, err, hash);
}

int RunUserList(const StoreLocation& where, std::ostream& out, std::ostream& err) {
  auto store = OpenSessionStore(where);
  if (!store.ok()) return Error(err, store.error().message);
  auto list = (*store)->ListInstructors();
  if (!list.ok()) return Error(err, list.error().message);
  for (const Instructor& i : *list) {
    out << i.name << "\t" << IsoTime(i.created_us) << (i.admin ? "\tadmin" : "") << "\n";
  }
  return 0;
}

int RunUserRemove(const std::string& name, const StoreLocation& where, std::ostream& out,
                  std::ostream& err) {
  auto store = OpenSessionStore(where);
  if (!store.ok()) return Error(err, store.error().message);
  auto who = FindByName(**store, name);
  if (!who.ok()) return Error(err, who.error().message);
  if (auto s = (*store)->RemoveInstructor(who->id, core::SystemNowUs()); !s.ok()) {
    return Error(err, s.error().message);
  }
  out << "instructor '" << name << "' removed (their sessions are kept)\n";
  return 0;
}

int RunUserPasswd(const std::string& name, const StoreLocation& where, std::istream& in,
                  std::ostream& out, std::ostream& err, const PasswordHashOptions& hash) {
  if (auto valid = ValidateUserName(name); !valid.ok()) return Error(err, valid.error().message);
  auto password = ReadPassword(name, in);
  if (!password.ok()) return Error(err, password.error().message);
  auto store = OpenSessionStore(where);
  if (!store.ok()) return Error(err, store.error().message);
  auto who = FindByName(**store, name);
  if (!who.ok()) return Error(err, who.error().message);
  auto hashed = HashPassword(*password, hash);
  if (!hashed.ok()) return Error(err, hashed.error().message);
  if (auto s = (*store)->UpdatePasswordHash(who->id, *hashed); !s.ok()) {
    return Error(err, s.error().message);
  }
  out << "password of '" << name << "' changed\n";
  return 0;
}

int RunBackup(const std::filesystem::path& target, const StoreLocation& where, std::ostream& out,
              std::ostream& err) {
  if (!where.database_url.empty()) {
    return Error(err,
                 "backup copies the station's SQLite file; for PostgreSQL use pg_dump, e.g. "
                 "pg_dump -Fc -f station.dump '<your --database URL>' (docs/scaling.md)");
  }
  if (target.empty()) return Error(err, "backup needs a target FILE");
  const auto source = SqliteSessionStore::DefaultPath(where.data_dir);
  if (!std::filesystem::exists(source)) {
    return Error(err, "no database at " + source.string() + " (check --data)");
  }
  auto store = SqliteSessionStore::Open(source);
  if (!store.ok()) return Error(err, store.error().message);
  if (auto s = (*store)->Backup(target); !s.ok()) return Error(err, s.error().message);
  out << "backed up " << source.string() << " to " << target.string() << "\n";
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
