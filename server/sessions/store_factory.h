// Which SessionStore a station uses: its own SQLite file in the data folder
// (the default), or a centre's shared PostgreSQL (`--database URL`, spec
// section 6).
#pragma once

#include <filesystem>
#include <memory>
#include <string>

#include "core/result.h"
#include "server/sessions/session_store.h"

namespace station::server::sessions {

struct StoreLocation {
  // "" (SQLite in data_dir) or postgresql://user@host:port/db.
  std::string database_url;
  std::filesystem::path data_dir = "./station-data";
  std::string station_name;  // "" = the host name
};

// `--database` when given, else env STATION_DATABASE, else "" (SQLite).
std::string ResolveDatabaseUrl(const std::string& flag);
// The host name, or "station" when it cannot be read.
std::string DefaultStationName();

// Opens (and migrates) the store. A bad URL or an unreachable server is an
// error naming the URL, password redacted.
core::Result<std::unique_ptr<SessionStore>> OpenSessionStore(const StoreLocation& where);

}  // namespace station::server::sessions
