// A thin RAII layer over the SQLite C API: one connection with a cache of
// prepared statements, parameters always bound (never spliced into SQL), and
// errors as core::Result with SQLite's message.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <string_view>

#include "core/result.h"

struct sqlite3;
struct sqlite3_stmt;

namespace station::server::sessions {

// A prepared statement, reset and cleared each time the connection hands it
// out. Not thread-safe (it belongs to one connection).
class Statement {
 public:
  explicit Statement(sqlite3_stmt* stmt) : stmt_(stmt) {}
  ~Statement();
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;

  // Parameters are 1-based, as in SQLite.
  Statement& Bind(int index, int64_t value);
  Statement& Bind(int index, double value);
  Statement& Bind(int index, std::string_view text);
  Statement& BindNull(int index);
  Statement& Bind(int index, const std::optional<int64_t>& value);

  // Advances: true when a row is available, false when done; error otherwise.
  core::Result<bool> Step();
  // Runs to completion (for statements without rows).
  core::Status Run();

  int64_t Int(int column) const;
  double Double(int column) const;
  std::string Text(int column) const;
  bool IsNull(int column) const;

  void Reset();

 private:
  sqlite3_stmt* stmt_;
};

class Database {
 public:
  struct Options {
    int busy_timeout_ms = 5000;
    // FULL: each commit is fsynced (safe against power loss); NORMAL: safe
    // against a process crash only (WAL is synced at checkpoints).
    bool synchronous_full = true;
    bool read_only = false;
  };

  // Opens (creating if needed, unless read_only) with WAL, foreign keys on and
  // a busy timeout.
  static core::Result<std::unique_ptr<Database>> Open(const std::filesystem::path& path,
                                                      const Options& options);
  ~Database();
  Database(const Database&) = delete;
  Database& operator=(const Database&) = delete;

  // Runs SQL without parameters (schema, pragmas): one or more statements.
  core::Status Exec(const std::string& sql);
  // A cached prepared statement for `sql`, reset with bindings cleared. The
  // reference stays valid for the connection's life.
  core::Result<Statement*> Prepare(const std::string& sql);
  // Runs a single-value query such as "PRAGMA user_version".
  core::Result<int64_t> QueryInt(const std::string& sql);
  // Copies the whole database into a new file at `target` (SQLite's online
  // backup API; `target` is replaced).
  core::Status BackupTo(const std::filesystem::path& target);
  int64_t LastInsertRowId() const;
  int Changes() const;
  std::string LastError() const;

  // BEGIN IMMEDIATE (takes the write lock now, so a busy database fails at
  // the start rather than halfway), COMMIT, ROLLBACK.
  core::Status Begin();
  core::Status Commit();
  void Rollback();

 private:
  explicit Database(sqlite3* db) : db_(db) {}
  sqlite3* db_;
  std::map<std::string, std::unique_ptr<Statement>> statements_;
};

// Rolls back unless Commit() was called: a failed write leaves nothing behind.
class Transaction {
 public:
  explicit Transaction(Database& db) : db_(db) {}
  ~Transaction();
  core::Status Begin();
  core::Status Commit();

 private:
  Database& db_;
  bool open_ = false;
};

}  // namespace station::server::sessions
