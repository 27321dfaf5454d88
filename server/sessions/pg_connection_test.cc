// Tests of the libpq layer's pure parts: URL redaction and array literals.
#include "server/sessions/pg_connection.h"

#include <gtest/gtest.h>

namespace station::server::sessions {
namespace {

TEST(RedactPgUrl, HidesPasswordsOnly) {
  EXPECT_EQ(RedactPgUrl("postgresql://ann:s3cr%40t@db.lan:5432/station"),
            "postgresql://ann:***@db.lan:5432/station");
  EXPECT_EQ(RedactPgUrl("postgresql://ann@db.lan/station?password=x&sslmode=require"),
            "postgresql://ann@db.lan/station?password=***&sslmode=require");
  EXPECT_EQ(RedactPgUrl("postgresql://ann@db.lan:5432/station"),
            "postgresql://ann@db.lan:5432/station");
  EXPECT_EQ(RedactPgUrl("postgres://db/x"), "postgres://db/x");
}

TEST(IsPgUrl, AcceptsBothSchemes) {
  EXPECT_TRUE(IsPgUrl("postgresql://h/db"));
  EXPECT_TRUE(IsPgUrl("postgres://h/db"));
  EXPECT_FALSE(IsPgUrl("mysql://h/db"));
  EXPECT_FALSE(IsPgUrl("/var/lib/station.db"));
  EXPECT_FALSE(IsPgUrl(""));
}

TEST(PgArrayBuilder, QuotesTextAndWritesExactNumbers) {
  EXPECT_EQ(PgArrayBuilder().Finish(), "{}");
  EXPECT_EQ(PgArrayBuilder().Add(int64_t{-3}).Add(int64_t{7}).AddNull().Finish(), "{-3,7,NULL}");
  EXPECT_EQ(PgArrayBuilder().Add(true).Add(false).Finish(), "{t,f}");
  EXPECT_EQ(PgArrayBuilder().Add(0.1).Add(-2.5e-300).Finish(), "{0.1,-2.5e-300}");
  EXPECT_EQ(PgArrayBuilder()
                .Add(std::string_view("a,b"))
                .Add(std::string_view(""))
                .Add(std::string_view("NULL"))
                .Add(std::string_view("q\"b\\s"))
                .Finish(),
            R"({"a,b","","NULL","q\"b\\s"})");
}

}  // namespace
}  // namespace station::server::sessions
