// The sessions part of station-server in one object: the store in the data
// folder, accounts, the session service, and their hook-up to the server
// (REST routes, pose observer, browser view/shot messages, session events).
#pragma once

#include <filesystem>
#include <memory>

#include "core/result.h"
#include "server/sessions/accounts.h"
#include "server/sessions/retention.h"
#include "server/sessions/session_service.h"
#include "server/sessions/sqlite_session_store.h"
#include "server/sessions/store_factory.h"
#include "server/station_server.h"

namespace station::server::sessions {

struct SessionsModuleOptions {
  AccountsOptions accounts;
  SessionServiceOptions service;
  SqliteSessionStoreOptions store;  // for the default SQLite store
  // "" : SQLite in the data folder; postgresql://... : a centre's database.
  std::string database_url;
  std::string station_name;  // "" = the host name
  RetentionOptions retention;
};

class SessionsModule {
 public:
  // Opens (or creates) `data_dir`/station.db, or the database at
  // options.database_url. `setup` is what each session
  // records at start (calibration card, registration, CT targets).
  static core::Result<std::unique_ptr<SessionsModule>> Open(const std::filesystem::path& data_dir,
                                                            SetupProvider setup,
                                                            SessionsModuleOptions options = {});

  // Before server.Start(): adds the routes and hooks. The module must
  // outlive the server's threads; call Detach() before the server stops.
  void Attach(server::StationServer& server);
  // Stops a running session (announcing it while live clients are still
  // connected), then stops forwarding events to the server.
  void Detach();

  SessionService& service() { return *service_; }
  Accounts& accounts() { return *accounts_; }
  SessionStore& store() { return *store_; }

 private:
  SessionsModule() = default;
  std::unique_ptr<SessionStore> store_;
  std::unique_ptr<Accounts> accounts_;
  std::unique_ptr<SessionService> service_;
  std::unique_ptr<RetentionJob> retention_;
};

}  // namespace station::server::sessions
