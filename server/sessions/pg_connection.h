// A thin RAII layer over libpq: one connection, statements prepared once per
// connection by name, parameters always sent apart from the SQL, and errors
// as core::Result with the server's message.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <string_view>
#include <vector>

#include "core/result.h"

struct pg_conn;
struct pg_result;

namespace station::server::sessions {

// `url` with any password replaced by "***", for messages and logs.
std::string RedactPgUrl(const std::string& url);
// True for "postgresql://..." and "postgres://..." URLs.
bool IsPgUrl(std::string_view url);

// The rows of one statement. Values are text (libpq's text format).
class PgResult {
 public:
  explicit PgResult(pg_result* result);
  ~PgResult();
  PgResult(PgResult&& other) noexcept;
  PgResult& operator=(PgResult&& other) = delete;
  PgResult(const PgResult&) = delete;
  PgResult& operator=(const PgResult&) = delete;

  int rows() const;
  bool IsNull(int row, int column) const;
  std::string Text(int row, int column) const;
  int64_t Int(int row, int column) const;
  double Double(int row, int column) const;
  bool Bool(int row, int column) const;
  // Rows changed by an INSERT/UPDATE/DELETE.
  int64_t Affected() const;

 private:
  pg_result* result_;
};

// Parameters in text form; nullopt is SQL NULL.
using PgParams = std::vector<std::optional<std::string>>;

// Not thread-safe: one connection belongs to one thread at a time.
class PgConnection {
 public:
  // Connects (a `connect_timeout` of `connect_timeout_s` unless the URL sets
  // one). The error names the URL, password redacted.
  static core::Result<std::unique_ptr<PgConnection>> Connect(const std::string& url,
                                                             int connect_timeout_s);
  ~PgConnection();
  PgConnection(const PgConnection&) = delete;
  PgConnection& operator=(const PgConnection&) = delete;

  // False once the server went away (a restart, a network cut).
  bool healthy() const;
  // Runs SQL without parameters (schema, BEGIN/COMMIT): one or more statements.
  core::Status Exec(const std::string& sql);
  // Runs `sql` ($1, $2, ...) with `params`, preparing it under `name` on first
  // use on this connection.
  core::Result<PgResult> Prepared(const std::string& name, const std::string& sql,
                                  const PgParams& params);
  // An unprepared statement with parameters (schema checks, one-off admin).
  core::Result<PgResult> Query(const std::string& sql, const PgParams& params = {});

 private:
  explicit PgConnection(pg_conn* conn) : conn_(conn) {}
  core::Result<PgResult> Check(pg_result* result);
  pg_conn* conn_;
  std::set<std::string> prepared_;
};

// Builds a PostgreSQL array literal ('{1,NULL,"a\"b"}') for one parameter,
// so that a whole batch of rows goes in one statement through unnest().
class PgArrayBuilder {
 public:
  PgArrayBuilder& Add(int64_t value);
  PgArrayBuilder& Add(double value);  // shortest text that reads back exactly
  PgArrayBuilder& Add(bool value);
  PgArrayBuilder& Add(std::string_view text);
  PgArrayBuilder& AddNull();
  std::string Finish() const { return text_ + "}"; }

 private:
  void Separate();
  std::string text_ = "{";
  bool first_ = true;
};

}  // namespace station::server::sessions
