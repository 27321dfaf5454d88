// Tests of the account and trainee REST routes through the server's router:
// admin only (401, 403), create / reset / remove with the last admin kept,
// /api/me, trainee rename and merge.
#include "server/sessions/account_routes.h"

#include <gtest/gtest.h>

#include "server/net/route_call_test_support.h"
#include "server/sessions/sqlite_session_store.h"
#include "server/sessions/test_util.h"

namespace station::server::sessions {
namespace {

using nlohmann::json;
using server::net::HttpRequest;
using server::net::HttpResponse;

constexpr const char* kPassword = "tibia-fibula-42";

class AccountRoutesTest : public ::testing::Test {
 protected:
  AccountRoutesTest() {
    store_ = std::move(SqliteSessionStore::Open(dir_ / "station.db")).value();
    AccountsOptions options;
    options.hash = PasswordHashOptions::Minimum();
    accounts_ = std::make_unique<Accounts>(*store_, options);
    service_ = std::make_unique<SessionService>(*store_, SetupProvider{});
    AddSessionRoutes(router_, *accounts_, *service_);
    // The first account is the admin.
    STATION_CHECK(accounts_->CreateInstructor("ann", kPassword).ok(), "admin");
    STATION_CHECK(accounts_->CreateInstructor("bea", kPassword).ok(), "instructor");
  }

  HttpResponse Call(const std::string& method, const std::string& target,
                    const std::string& body = "", const std::string& token = "") {
    return server::net::testing::CallRoute(router_, method, target, body, token);
  }
  std::string Login(const std::string& user, const std::string& password = kPassword) {
    auto r = Call("POST", "/api/login", json{{"user", user}, {"password", password}}.dump());
    STATION_CHECK(r.status == 200, r.body);
    return json::parse(r.body)["token"];
  }
  int64_t IdOf(const std::string& name) { return store_->FindInstructor(name).value()->id; }

  testing::TempDir dir_;
  std::unique_ptr<SqliteSessionStore> store_;
  std::unique_ptr<Accounts> accounts_;
  std::unique_ptr<SessionService> service_;
  server::net::Router router_;
};

TEST_F(AccountRoutesTest, MeTellsWhoAndWhetherAdmin) {
  auto me = Call("GET", "/api/me", "", Login("ann"));
  ASSERT_EQ(me.status, 200) << me.body;
  EXPECT_EQ(json::parse(me.body)["name"], "ann");
  EXPECT_EQ(json::parse(me.body)["admin"], true);
  EXPECT_EQ(json::parse(Call("GET", "/api/me", "", Login("bea")).body)["admin"], false);
  EXPECT_EQ(Call("GET", "/api/me").status, 401);
}

TEST_F(AccountRoutesTest, UserManagementIsForAdminsOnly) {
  const std::string bea = Login("bea");
  const std::string id = std::to_string(IdOf("ann"));
  EXPECT_EQ(Call("GET", "/api/users", "", bea).status, 403);
  EXPECT_EQ(Call("POST", "/api/users", R"({"name":"cal","password":"x"})", bea).status, 403);
  EXPECT_EQ(Call("DELETE", "/api/users/" + id, "", bea).status, 403);
  EXPECT_EQ(Call("POST", "/api/users/" + id + "/password", R"({"password":"p"})", bea).status, 403);
  EXPECT_EQ(Call("GET", "/api/users").status, 401);
  EXPECT_EQ(store_->ListInstructors().value().size(), 2u);  // nothing changed
}

TEST_F(AccountRoutesTest, AdminCreatesResetsAndRemovesAccounts) {
  const std::string ann = Login("ann");
  auto list = Call("GET", "/api/users", "", ann);
  ASSERT_EQ(list.status, 200);
  const auto users = json::parse(list.body)["users"];
  ASSERT_EQ(users.size(), 2u);
  EXPECT_EQ(users[0]["name"], "ann");
  EXPECT_FALSE(users[0].contains("password_hash"));
  auto created = Call("POST", "/api/users",
                      json{{"name", "cal"}, {"password", kPassword}, {"admin", true}}.dump(), ann);
  ASSERT_EQ(created.status, 201) << created.body;
  EXPECT_EQ(json::parse(created.body)["admin"], true);
  EXPECT_EQ(
      Call("POST", "/api/users", json{{"name", "cal"}, {"password", kPassword}}.dump(), ann).status,
      409);
  EXPECT_EQ(Call("POST", "/api/users", R"({"name":"dan","password":"password"})", ann).status,
            400);  // a common password
  EXPECT_EQ(
      Call("POST", "/api/users", R"({"name":"dan","password":"x","admin":"yes"})", ann).status,
      400);
  // A reset ends bea's logins and the new password works.
  const std::string bea = Login("bea");
  const std::string bea_id = std::to_string(IdOf("bea"));
  ASSERT_EQ(
      Call("POST", "/api/users/" + bea_id + "/password", R"({"password":"patella-femur-77"})", ann)
          .status,
      204);
  EXPECT_EQ(Call("GET", "/api/me", "", bea).status, 401);
  EXPECT_EQ(Call("GET", "/api/me", "", Login("bea", "patella-femur-77")).status, 200);
  ASSERT_EQ(Call("DELETE", "/api/users/" + bea_id, "", ann).status, 204);
  EXPECT_EQ(Call("DELETE", "/api/users/" + bea_id, "", ann).status, 404);
  EXPECT_EQ(Call("DELETE", "/api/users/abc", "", ann).status, 400);
  EXPECT_EQ(json::parse(Call("GET", "/api/users", "", ann).body)["users"].size(), 2u);
}

TEST_F(AccountRoutesTest, TheLastAdminCannotBeRemoved) {
  const std::string ann = Login("ann");
  auto r = Call("DELETE", "/api/users/" + std::to_string(IdOf("ann")), "", ann);
  EXPECT_EQ(r.status, 409);
  EXPECT_NE(json::parse(r.body)["error"].get<std::string>().find("last admin"), std::string::npos);
  EXPECT_EQ(Call("GET", "/api/me", "", ann).status, 200);
}

TEST_F(AccountRoutesTest, RenamesAndMergesTrainees) {
  const std::string bea = Login("bea");  // any instructor
  const int64_t instructor = IdOf("bea");
  for (const char* name : {"Bob S", "Bob S", "Bob Smith"}) {
    ASSERT_TRUE(store_->CreateSession(name, "", SessionMode::kLive, instructor, 1).ok());
  }
  auto list = json::parse(Call("GET", "/api/trainees", "", bea).body)["trainees"];
  ASSERT_EQ(list.size(), 2u);
  EXPECT_EQ(list[0]["name"], "Bob S");
  EXPECT_EQ(list[0]["sessions"], 2);
  const std::string from = std::to_string(list[0]["id"].get<int64_t>());
  const int64_t into = list[1]["id"];
  EXPECT_EQ(
      Call("POST", "/api/trainees/" + from + "/rename", R"({"name":"Bob Smith"})", bea).status,
      409);
  EXPECT_EQ(Call("POST", "/api/trainees/" + from + "/rename", R"({"name":"a\u0001"})", bea).status,
            400);
  auto renamed = Call("POST", "/api/trainees/" + from + "/rename", R"({"name":"Robert S"})", bea);
  ASSERT_EQ(renamed.status, 200) << renamed.body;
  auto merged = Call("POST", "/api/trainees/" + from + "/merge", json{{"into", into}}.dump(), bea);
  ASSERT_EQ(merged.status, 200) << merged.body;
  EXPECT_EQ(json::parse(merged.body)["moved"], 2);
  EXPECT_EQ(
      Call("POST", "/api/trainees/" + from + "/merge", json{{"into", into}}.dump(), bea).status,
      404);
  EXPECT_EQ(Call("POST", "/api/trainees/" + from + "/merge", R"({"into":"x"})", bea).status, 400);
  list = json::parse(Call("GET", "/api/trainees", "", bea).body)["trainees"];
  ASSERT_EQ(list.size(), 1u);
  EXPECT_EQ(list[0]["sessions"], 3);
  EXPECT_EQ(Call("GET", "/api/trainees").status, 401);
}

}  // namespace
}  // namespace station::server::sessions
