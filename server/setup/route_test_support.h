// What the set-up route tests share: a fresh SQLite store with one logged-in
// instructor ("ann"), a router the test adds its routes to, and a Call that
// sends a request through it as a socket would (with ann's token unless the
// test gives another, "" for none).
#pragma once

#include <filesystem>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>

#include "core/check.h"
#include "server/net/route_call_test_support.h"
#include "server/net/router.h"
#include "server/sessions/accounts.h"
#include "server/sessions/sqlite_session_store.h"

namespace station::server::setup::testing {

class InstructorRoutes {
 public:
  // The store lives at `db_path`; the password hash is the cheapest allowed.
  explicit InstructorRoutes(const std::filesystem::path& db_path) {
    store_ = std::move(sessions::SqliteSessionStore::Open(db_path)).value();
    sessions::AccountsOptions options;
    options.hash = sessions::PasswordHashOptions::Minimum();
    accounts_ = std::make_unique<sessions::Accounts>(*store_, options);
    STATION_CHECK(accounts_->CreateInstructor("ann", "tibia-fibula-42").ok(), "instructor");
    token_ = accounts_->Login("ann", "tibia-fibula-42", "192.0.2.1").token.token;
    STATION_CHECK(!token_.empty(), "login");
  }

  sessions::Accounts& accounts() { return *accounts_; }
  net::Router& router() { return router_; }
  const std::string& token() const { return token_; }

  net::HttpResponse Call(const std::string& method, const std::string& target,
                         const std::string& body = "", std::optional<std::string> token = {},
                         const std::string& content_type = "application/json") {
    return net::testing::CallRoute(router_, method, target, body, token.value_or(token_),
                                   content_type);
  }

  // The "error" of a JSON error body ("" when it has none).
  static std::string Error(const net::HttpResponse& r) {
    return nlohmann::json::parse(r.body).value("error", "");
  }

 private:
  std::unique_ptr<sessions::SqliteSessionStore> store_;
  std::unique_ptr<sessions::Accounts> accounts_;
  net::Router router_;
  std::string token_;
};

}  // namespace station::server::setup::testing
