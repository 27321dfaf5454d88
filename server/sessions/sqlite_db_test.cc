// Tests of the SQLite RAII layer.
#include "server/sessions/sqlite_db.h"

#include <gtest/gtest.h>

#include "server/sessions/test_util.h"

namespace station::server::sessions {
namespace {

TEST(Database, BindsParametersAndReadsRows) {
  testing::TempDir dir;
  auto db = Database::Open(dir / "t.db", {});
  ASSERT_TRUE(db.ok()) << db.error().message;
  ASSERT_TRUE((*db)->Exec("CREATE TABLE t (a INTEGER, b REAL, c TEXT)").ok());
  auto insert = (*db)->Prepare("INSERT INTO t VALUES (?1, ?2, ?3)");
  ASSERT_TRUE(insert.ok());
  // A value that would break naive SQL splicing goes in and out intact.
  const std::string tricky = "O'Brien\"; DROP TABLE t; --";
  ASSERT_TRUE((*insert)->Bind(1, int64_t{42}).Bind(2, 1.5).Bind(3, tricky).Run().ok());
  auto select = (*db)->Prepare("SELECT a, b, c FROM t");
  ASSERT_TRUE(select.ok());
  auto row = (*select)->Step();
  ASSERT_TRUE(row.ok() && *row);
  EXPECT_EQ((*select)->Int(0), 42);
  EXPECT_DOUBLE_EQ((*select)->Double(1), 1.5);
  EXPECT_EQ((*select)->Text(2), tricky);
  (*select)->Reset();
  EXPECT_EQ((*db)->QueryInt("SELECT COUNT(*) FROM t").value(), 1);
}

TEST(Database, CachesPreparedStatements) {
  testing::TempDir dir;
  auto db = Database::Open(dir / "t.db", {});
  ASSERT_TRUE(db.ok());
  auto a = (*db)->Prepare("SELECT 1");
  auto b = (*db)->Prepare("SELECT 1");
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(*a, *b);
}

TEST(Database, ReportsBadSqlWithSqliteMessage) {
  testing::TempDir dir;
  auto db = Database::Open(dir / "t.db", {});
  ASSERT_TRUE(db.ok());
  auto bad = (*db)->Prepare("SELEC nonsense");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.error().message.find("syntax error"), std::string::npos) << bad.error().message;
}

TEST(Database, OpensInWalModeWithForeignKeys) {
  testing::TempDir dir;
  auto db = Database::Open(dir / "t.db", {});
  ASSERT_TRUE(db.ok());
  auto mode = (*db)->Prepare("PRAGMA journal_mode");
  ASSERT_TRUE(mode.ok());
  ASSERT_TRUE((*mode)->Step().value());
  EXPECT_EQ((*mode)->Text(0), "wal");
  (*mode)->Reset();
  EXPECT_EQ((*db)->QueryInt("PRAGMA foreign_keys").value(), 1);
}

TEST(Database, FailsClearlyOnUnopenablePath) {
  auto db = Database::Open("/nonexistent-folder/x/y.db", {});
  ASSERT_FALSE(db.ok());
  EXPECT_NE(db.error().message.find("cannot open database"), std::string::npos);
}

TEST(Transaction, RollsBackUnlessCommitted) {
  testing::TempDir dir;
  auto db = Database::Open(dir / "t.db", {});
  ASSERT_TRUE(db.ok());
  ASSERT_TRUE((*db)->Exec("CREATE TABLE t (a INTEGER)").ok());
  {
    Transaction tx(**db);
    ASSERT_TRUE(tx.Begin().ok());
    ASSERT_TRUE((*db)->Exec("INSERT INTO t VALUES (1)").ok());
  }
  EXPECT_EQ((*db)->QueryInt("SELECT COUNT(*) FROM t").value(), 0);
  {
    Transaction tx(**db);
    ASSERT_TRUE(tx.Begin().ok());
    ASSERT_TRUE((*db)->Exec("INSERT INTO t VALUES (1)").ok());
    ASSERT_TRUE(tx.Commit().ok());
  }
  EXPECT_EQ((*db)->QueryInt("SELECT COUNT(*) FROM t").value(), 1);
}

}  // namespace
}  // namespace station::server::sessions
