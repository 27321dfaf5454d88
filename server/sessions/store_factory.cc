// Picks and opens the SessionStore named by the command line.
#include "server/sessions/store_factory.h"

#include <unistd.h>

#include <cstdlib>

#include "server/sessions/pg_connection.h"
#include "server/sessions/pg_session_store.h"
#include "server/sessions/sqlite_session_store.h"

namespace station::server::sessions {

std::string ResolveDatabaseUrl(const std::string& flag) {
  if (!flag.empty()) return flag;
  const char* env = std::getenv("STATION_DATABASE");
  return env ? std::string(env) : std::string();
}

std::string DefaultStationName() {
  char name[256] = {};
  if (::gethostname(name, sizeof name - 1) != 0 || name[0] == '\0') return "station";
  return name;
}

core::Result<std::unique_ptr<SessionStore>> OpenSessionStore(const StoreLocation& where) {
  const std::string station =
      where.station_name.empty() ? DefaultStationName() : where.station_name;
  if (where.database_url.empty()) {
    SqliteSessionStoreOptions options;
    options.station_name = station;
    auto store = SqliteSessionStore::Open(SqliteSessionStore::DefaultPath(where.data_dir), options);
    if (!store.ok()) return store.error();
    return std::unique_ptr<SessionStore>(std::move(store).value());
  }
  if (!IsPgUrl(where.database_url)) {
    return core::Fail("--database '" + RedactPgUrl(where.database_url) +
                      "': expected postgresql://user@host:port/db (or nothing for SQLite in "
                      "--data)");
  }
  PgSessionStoreOptions options;
  options.station_name = station;
  auto store = PgSessionStore::Open(where.database_url, options);
  if (!store.ok()) return store.error();
  return std::unique_ptr<SessionStore>(std::move(store).value());
}

}  // namespace station::server::sessions
