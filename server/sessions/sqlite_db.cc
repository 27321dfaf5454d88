// RAII wrappers over the SQLite C API.
#include "server/sessions/sqlite_db.h"

#include <sqlite3.h>

#include <limits>

#include "core/check.h"

namespace station::server::sessions {

Statement::~Statement() { sqlite3_finalize(stmt_); }

Statement& Statement::Bind(int index, int64_t value) {
  sqlite3_bind_int64(stmt_, index, static_cast<sqlite3_int64>(value));
  return *this;
}

Statement& Statement::Bind(int index, double value) {
  sqlite3_bind_double(stmt_, index, value);
  return *this;
}

Statement& Statement::Bind(int index, std::string_view text) {
  STATION_CHECK(text.size() < static_cast<size_t>(std::numeric_limits<int>::max()),
                "text parameter too large");
  // SQLITE_TRANSIENT: SQLite copies, so the caller's buffer may go away.
  sqlite3_bind_text(stmt_, index, text.data(), static_cast<int>(text.size()), SQLITE_TRANSIENT);
  return *this;
}

Statement& Statement::BindNull(int index) {
  sqlite3_bind_null(stmt_, index);
  return *this;
}

Statement& Statement::Bind(int index, const std::optional<int64_t>& value) {
  return value ? Bind(index, *value) : BindNull(index);
}

core::Result<bool> Statement::Step() {
  const int rc = sqlite3_step(stmt_);
  if (rc == SQLITE_ROW) return true;
  if (rc == SQLITE_DONE) return false;
  return core::Fail(std::string("database: ") + sqlite3_errmsg(sqlite3_db_handle(stmt_)));
}

core::Status Statement::Run() {
  for (;;) {
    auto row = Step();
    if (!row.ok()) return row.error();
    if (!*row) return core::OkStatus();
  }
}

int64_t Statement::Int(int column) const { return sqlite3_column_int64(stmt_, column); }

double Statement::Double(int column) const { return sqlite3_column_double(stmt_, column); }

std::string Statement::Text(int column) const {
  const auto* text = sqlite3_column_text(stmt_, column);
  if (text == nullptr) return {};
  return std::string(reinterpret_cast<const char*>(text),
                     static_cast<size_t>(sqlite3_column_bytes(stmt_, column)));
}

bool Statement::IsNull(int column) const {
  return sqlite3_column_type(stmt_, column) == SQLITE_NULL;
}

void Statement::Reset() {
  sqlite3_reset(stmt_);
  sqlite3_clear_bindings(stmt_);
}

core::Result<std::unique_ptr<Database>> Database::Open(const std::filesystem::path& path,
                                                       const Options& options) {
  sqlite3* raw = nullptr;
  const int flags =
      (options.read_only ? SQLITE_OPEN_READONLY : SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE) |
      SQLITE_OPEN_NOMUTEX;
  const int rc = sqlite3_open_v2(path.c_str(), &raw, flags, nullptr);
  std::unique_ptr<Database> db(new Database(raw));
  if (rc != SQLITE_OK) {
    return core::Fail("cannot open database '" + path.string() +
                      "': " + (raw ? sqlite3_errmsg(raw) : sqlite3_errstr(rc)));
  }
  sqlite3_extended_result_codes(raw, 1);
  sqlite3_busy_timeout(raw, options.busy_timeout_ms);
  std::string pragmas = "PRAGMA foreign_keys=ON;";
  if (!options.read_only) {
    pragmas += "PRAGMA journal_mode=WAL;";
    pragmas += options.synchronous_full ? "PRAGMA synchronous=FULL;" : "PRAGMA synchronous=NORMAL;";
  }
  if (auto s = db->Exec(pragmas); !s.ok()) {
    return core::Fail("cannot open database '" + path.string() + "': " + s.error().message);
  }
  return db;
}

Database::~Database() {
  statements_.clear();  // finalize before close
  sqlite3_close(db_);
}

core::Status Database::Exec(const std::string& sql) {
  char* message = nullptr;
  if (sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &message) != SQLITE_OK) {
    std::string text = message ? message : sqlite3_errmsg(db_);
    sqlite3_free(message);
    return core::Fail("database: " + text);
  }
  return core::OkStatus();
}

core::Result<Statement*> Database::Prepare(const std::string& sql) {
  auto it = statements_.find(sql);
  if (it == statements_.end()) {
    sqlite3_stmt* stmt = nullptr;
    if (sqlite3_prepare_v3(db_, sql.c_str(), static_cast<int>(sql.size()),
                           SQLITE_PREPARE_PERSISTENT, &stmt, nullptr) != SQLITE_OK) {
      return core::Fail(std::string("database: ") + sqlite3_errmsg(db_));
    }
    it = statements_.emplace(sql, std::make_unique<Statement>(stmt)).first;
  }
  it->second->Reset();
  return it->second.get();
}

core::Result<int64_t> Database::QueryInt(const std::string& sql) {
  auto stmt = Prepare(sql);
  if (!stmt.ok()) return stmt.error();
  auto row = (*stmt)->Step();
  if (!row.ok()) return row.error();
  if (!*row) return core::Fail("database: no row for '" + sql + "'");
  const int64_t value = (*stmt)->Int(0);
  (*stmt)->Reset();
  return value;
}

core::Status Database::BackupTo(const std::filesystem::path& target) {
  std::error_code ec;
  std::filesystem::remove(target, ec);  // a fresh file, not pages over an old one
  sqlite3* raw = nullptr;
  const int rc =
      sqlite3_open_v2(target.c_str(), &raw, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE, nullptr);
  std::unique_ptr<Database> copy(new Database(raw));
  if (rc != SQLITE_OK) {
    return core::Fail("cannot create backup '" + target.string() +
                      "': " + (raw ? sqlite3_errmsg(raw) : sqlite3_errstr(rc)));
  }
  sqlite3_backup* backup = sqlite3_backup_init(raw, "main", db_, "main");
  if (backup == nullptr) {
    return core::Fail("cannot back up to '" + target.string() + "': " + sqlite3_errmsg(raw));
  }
  // All pages in one step: the caller holds the writer, so nothing changes
  // underneath, and readers are not blocked by a read of the WAL snapshot.
  const int step = sqlite3_backup_step(backup, -1);
  const int finish = sqlite3_backup_finish(backup);
  if (step != SQLITE_DONE || finish != SQLITE_OK) {
    return core::Fail("backup to '" + target.string() + "' failed: " + sqlite3_errmsg(raw));
  }
  return core::OkStatus();
}

int64_t Database::LastInsertRowId() const { return sqlite3_last_insert_rowid(db_); }

int Database::Changes() const { return sqlite3_changes(db_); }

std::string Database::LastError() const { return sqlite3_errmsg(db_); }

core::Status Database::Begin() { return Exec("BEGIN IMMEDIATE"); }

core::Status Database::Commit() { return Exec("COMMIT"); }

void Database::Rollback() {
  if (!sqlite3_get_autocommit(db_)) sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
}

Transaction::~Transaction() {
  if (open_) db_.Rollback();
}

core::Status Transaction::Begin() {
  STATION_RETURN_IF_ERROR(db_.Begin());
  open_ = true;
  return core::OkStatus();
}

core::Status Transaction::Commit() {
  STATION_CHECK(open_, "Transaction::Commit without Begin");
  if (auto s = db_.Commit(); !s.ok()) {
    db_.Rollback();
    open_ = false;
    return s;
  }
  open_ = false;
  return core::OkStatus();
}

}  // namespace station::server::sessions
