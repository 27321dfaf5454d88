// Tests of `station-server user add|list|remove|passwd` and `backup`.
#include "server/sessions/user_command.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <sstream>

#include "server/sessions/sqlite_session_store.h"
#include "server/sessions/test_util.h"

namespace station::server::sessions {
namespace {

TEST(RunUserAdd, CreatesTheInstructorFromOneStdinLine) {
  testing::TempDir dir;
  std::istringstream in("tibia-fibula-42\r\nignored second line\n");
  std::ostringstream out, err;
  ASSERT_EQ(RunUserAdd("ann", dir / "data", in, out, err, PasswordHashOptions::Minimum()), 0)
      << err.str();
  EXPECT_NE(out.str().find("instructor 'ann' created"), std::string::npos);
  auto store = std::move(SqliteSessionStore::Open(dir / "data" / "station.db")).value();
  auto ann = store->FindInstructor("ann").value();
  ASSERT_TRUE(ann.has_value());
  EXPECT_TRUE(VerifyPassword("tibia-fibula-42", ann->password_hash));  // CR stripped
}

TEST(RunUserAdd, FailsWithOneLineAndCreatesNothing) {
  testing::TempDir dir;
  const auto options = PasswordHashOptions::Minimum();
  {
    std::istringstream in("");
    std::ostringstream out, err;
    EXPECT_EQ(RunUserAdd("ann", dir.path(), in, out, err, options), 1);
    EXPECT_NE(err.str().find("no password"), std::string::npos);
  }
  {
    std::istringstream in("short\n");
    std::ostringstream out, err;
    EXPECT_EQ(RunUserAdd("ann", dir.path(), in, out, err, options), 1);
    EXPECT_NE(err.str().find("too short"), std::string::npos);
    const std::string text = err.str();
    EXPECT_EQ(std::count(text.begin(), text.end(), '\n'), 1);  // one line
  }
  {
    std::istringstream in("tibia-fibula-42\n");
    std::ostringstream out, err;
    EXPECT_EQ(RunUserAdd("", dir.path(), in, out, err, options), 1);
    EXPECT_NE(err.str().find("empty"), std::string::npos);
  }
  EXPECT_FALSE(std::filesystem::exists(dir / "station.db"));
  {
    std::istringstream in1("tibia-fibula-42\n"), in2("other-password-9\n");
    std::ostringstream out, err;
    EXPECT_EQ(RunUserAdd("ann", dir.path(), in1, out, err, options), 0);
    EXPECT_EQ(RunUserAdd("ann", dir.path(), in2, out, err, options), 1);
    EXPECT_NE(err.str().find("already exists"), std::string::npos);
  }
}

// add, list, passwd, remove on the station's SQLite file, as an admin would.
TEST(UserCommands, ListPasswdAndRemove) {
  testing::TempDir dir;
  const StoreLocation where{.data_dir = dir / "data", .station_name = "bay-1"};
  const auto hash = PasswordHashOptions::Minimum();
  std::ostringstream out, err;
  {
    std::istringstream a("tibia-fibula-42\n"), b("femur-patella-7\n");
    ASSERT_EQ(RunUserAdd("zed", where, a, out, err, hash), 0) << err.str();
    ASSERT_EQ(RunUserAdd("ann", where, b, out, err, hash, /*admin=*/true), 0) << err.str();
  }
  std::ostringstream listed;
  ASSERT_EQ(RunUserList(where, listed, err), 0) << err.str();
  const std::string text = listed.str();
  EXPECT_EQ(std::count(text.begin(), text.end(), '\n'), 2);
  EXPECT_LT(text.find("ann\t"), text.find("zed\t"));  // name order
  EXPECT_NE(text.find("T"), std::string::npos);       // ISO 8601 time
  // zed, the first account, and ann (--admin) are admins.
  EXPECT_EQ(text.find("\tadmin\n"), text.find("\n") - 6);
  EXPECT_NE(text.rfind("\tadmin\n"), text.find("\tadmin\n"));
  {
    std::istringstream weak("zed\n");
    EXPECT_EQ(RunUserPasswd("zed", where, weak, out, err, hash), 1);  // the policy applies
    std::istringstream fresh("new-knee-scope-3\n");
    ASSERT_EQ(RunUserPasswd("zed", where, fresh, out, err, hash), 0) << err.str();
    std::istringstream other("new-knee-scope-3\n");
    std::ostringstream missing;
    EXPECT_EQ(RunUserPasswd("nobody", where, other, out, missing, hash), 1);
    EXPECT_NE(missing.str().find("no instructor 'nobody'"), std::string::npos);
  }
  {
    auto store = std::move(SqliteSessionStore::Open(dir / "data" / "station.db")).value();
    EXPECT_TRUE(
        VerifyPassword("new-knee-scope-3", store->FindInstructor("zed").value()->password_hash));
  }
  ASSERT_EQ(RunUserRemove("zed", where, out, err), 0) << err.str();
  std::ostringstream again;
  EXPECT_EQ(RunUserRemove("zed", where, out, again), 1);
  EXPECT_NE(again.str().find("no instructor 'zed'"), std::string::npos);
  std::ostringstream after;
  ASSERT_EQ(RunUserList(where, after, err), 0);
  EXPECT_EQ(after.str().find("zed"), std::string::npos);
  // ann is now the last admin.
  std::ostringstream last;
  EXPECT_EQ(RunUserRemove("ann", where, out, last), 1);
  EXPECT_NE(last.str().find("last admin"), std::string::npos) << last.str();
}

TEST(RunBackup, CopiesTheSqliteFileAndPointsPostgresAtPgDump) {
  testing::TempDir dir;
  const StoreLocation where{.data_dir = dir / "data"};
  std::ostringstream out, err;
  {
    std::istringstream in("tibia-fibula-42\n");
    ASSERT_EQ(RunUserAdd("ann", where, in, out, err, PasswordHashOptions::Minimum()), 0);
  }
  ASSERT_EQ(RunBackup(dir / "copy.db", where, out, err), 0) << err.str();
  auto copy = std::move(SqliteSessionStore::Open(dir / "copy.db")).value();
  EXPECT_TRUE(copy->FindInstructor("ann").value().has_value());
  EXPECT_EQ(copy->IntegrityCheck().value(), "ok");
  std::ostringstream none;
  EXPECT_EQ(RunBackup(dir / "x.db", StoreLocation{.data_dir = dir / "empty"}, out, none), 1);
  EXPECT_NE(none.str().find("no database at"), std::string::npos);
  EXPECT_FALSE(std::filesystem::exists(dir / "empty" / "station.db"));  // nothing created
  std::ostringstream pg;
  EXPECT_EQ(RunBackup(dir / "x.db", StoreLocation{.database_url = "postgresql://h/db"}, out, pg),
            1);
  EXPECT_NE(pg.str().find("pg_dump"), std::string::npos);
}

TEST(ScopedNoEcho, DoesNothingWithoutATerminal) {
  // Under ctest stdin is not a terminal; the guard must leave it alone.
  if (::isatty(0)) GTEST_SKIP() << "stdin is a terminal";
  ScopedNoEcho guard;
  EXPECT_FALSE(guard.active());
}

}  // namespace
}  // namespace station::server::sessions
