// Tests of `station-server user add`.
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

TEST(ScopedNoEcho, DoesNothingWithoutATerminal) {
  // Under ctest stdin is not a terminal; the guard must leave it alone.
  if (::isatty(0)) GTEST_SKIP() << "stdin is a terminal";
  ScopedNoEcho guard;
  EXPECT_FALSE(guard.active());
}

}  // namespace
}  // namespace station::server::sessions
