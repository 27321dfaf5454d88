// PgConnection: libpq calls, result ownership and array literals.
#include "server/sessions/pg_connection.h"

#include <libpq-fe.h>

#include <charconv>
#include <cstdlib>
#include <regex>
#include <utility>

namespace station::server::sessions {
namespace {

// libpq messages end with a newline; ours are one line.
std::string Trim(std::string text) {
  while (!text.empty() && (text.back() == '\n' || text.back() == ' ')) text.pop_back();
  for (char& c : text)
    if (c == '\n' || c == '\t') c = ' ';
  return text;
}

}  // namespace

std::string RedactPgUrl(const std::string& url) {
  // user:PASSWORD@ in the authority, and password=... among the parameters.
  static const std::regex kUserInfo(R"(^([a-z]+://[^/?#@:]*):[^/?#@]*@)");
  static const std::regex kParam(R"(([?&]password=)[^&]*)");
  std::string out = std::regex_replace(url, kUserInfo, "$1:***@");
  return std::regex_replace(out, kParam, "$1***");
}

bool IsPgUrl(std::string_view url) {
  return url.starts_with("postgresql://") || url.starts_with("postgres://");
}

PgResult::PgResult(pg_result* result) : result_(result) {}
PgResult::~PgResult() {
  if (result_) PQclear(result_);
}
PgResult::PgResult(PgResult&& other) noexcept : result_(std::exchange(other.result_, nullptr)) {}

int PgResult::rows() const { return PQntuples(result_); }
bool PgResult::IsNull(int row, int column) const { return PQgetisnull(result_, row, column) != 0; }
std::string PgResult::Text(int row, int column) const {
  return std::string(PQgetvalue(result_, row, column),
                     static_cast<size_t>(PQgetlength(result_, row, column)));
}
int64_t PgResult::Int(int row, int column) const {
  return std::strtoll(PQgetvalue(result_, row, column), nullptr, 10);
}
double PgResult::Double(int row, int column) const {
  return std::strtod(PQgetvalue(result_, row, column), nullptr);
}
bool PgResult::Bool(int row, int column) const {
  return PQgetvalue(result_, row, column)[0] == 't';
}
int64_t PgResult::Affected() const { return std::strtoll(PQcmdTuples(result_), nullptr, 10); }

core::Result<std::unique_ptr<PgConnection>> PgConnection::Connect(const std::string& url,
                                                                  int connect_timeout_s) {
  // The URL goes in as "dbname" (expanded by libpq); an explicit
  // connect_timeout in it wins over ours, which comes first.
  const std::string timeout = std::to_string(connect_timeout_s);
  const char* keys[] = {"connect_timeout", "dbname", nullptr};
  const char* values[] = {timeout.c_str(), url.c_str(), nullptr};
  PGconn* conn = PQconnectdbParams(keys, values, /*expand_dbname=*/1);
  if (conn == nullptr) return core::Unavailable("database " + RedactPgUrl(url) + ": out of memory");
  if (PQstatus(conn) != CONNECTION_OK) {
    std::string message = Trim(PQerrorMessage(conn));
    PQfinish(conn);
    return core::Unavailable("cannot connect to database " + RedactPgUrl(url) + ": " + message);
  }
  // Keep server notices (e.g. "relation already exists, skipping") out of stderr.
  PQsetNoticeProcessor(
      conn, [](void*, const char*) {}, nullptr);
  return std::unique_ptr<PgConnection>(new PgConnection(conn));
}

PgConnection::~PgConnection() { PQfinish(conn_); }

bool PgConnection::healthy() const { return PQstatus(conn_) == CONNECTION_OK; }

core::Result<PgResult> PgConnection::Check(pg_result* raw) {
  PgResult result(raw);
  const ExecStatusType status = raw ? PQresultStatus(raw) : PGRES_FATAL_ERROR;
  if (status == PGRES_COMMAND_OK || status == PGRES_TUPLES_OK) return result;
  std::string message = Trim(raw ? PQresultErrorMessage(raw) : PQerrorMessage(conn_));
  if (message.empty()) message = Trim(PQerrorMessage(conn_));
  if (!healthy()) {
    // Statements prepared on the lost session are gone with it.
    prepared_.clear();
    return core::Unavailable("database connection lost: " + message);
  }
  const char* state = raw ? PQresultErrorField(raw, PG_DIAG_SQLSTATE) : nullptr;
  if (state && std::string_view(state) == "23505") return core::Conflict(message);
  return core::Fail(message);
}

core::Status PgConnection::Exec(const std::string& sql) {
  auto result = Check(PQexec(conn_, sql.c_str()));
  if (!result.ok()) return result.error();
  return core::OkStatus();
}

namespace {
std::vector<const char*> ParamPointers(const PgParams& params) {
  std::vector<const char*> out;
  out.reserve(params.size());
  for (const auto& p : params) out.push_back(p ? p->c_str() : nullptr);
  return out;
}
}  // namespace

core::Result<PgResult> PgConnection::Prepared(const std::string& name, const std::string& sql,
                                              const PgParams& params) {
  if (!prepared_.contains(name)) {
    auto prepared = Check(PQprepare(conn_, name.c_str(), sql.c_str(), 0, nullptr));
    if (!prepared.ok()) return prepared.error();
    prepared_.insert(name);
  }
  const auto values = ParamPointers(params);
  return Check(PQexecPrepared(conn_, name.c_str(), static_cast<int>(values.size()), values.data(),
                              nullptr, nullptr, 0));
}

core::Result<PgResult> PgConnection::Query(const std::string& sql, const PgParams& params) {
  const auto values = ParamPointers(params);
  return Check(PQexecParams(conn_, sql.c_str(), static_cast<int>(values.size()), nullptr,
                            values.data(), nullptr, nullptr, 0));
}

void PgArrayBuilder::Separate() {
  if (!first_) text_ += ',';
  first_ = false;
}

PgArrayBuilder& PgArrayBuilder::Add(int64_t value) {
  Separate();
  text_ += std::to_string(value);
  return *this;
}

PgArrayBuilder& PgArrayBuilder::Add(double value) {
  Separate();
  char buffer[32];
  auto [end, ec] = std::to_chars(buffer, buffer + sizeof buffer, value);
  text_.append(buffer, end);
  return *this;
}

PgArrayBuilder& PgArrayBuilder::Add(bool value) {
  Separate();
  text_ += value ? 't' : 'f';
  return *this;
}

PgArrayBuilder& PgArrayBuilder::Add(std::string_view text) {
  Separate();
  // Always quoted, so "", "NULL" and "a,b" stay text; \ and " escaped.
  text_ += '"';
  for (char c : text) {
    if (c == '"' || c == '\\') text_ += '\\';
    text_ += c;
  }
  text_ += '"';
  return *this;
}

PgArrayBuilder& PgArrayBuilder::AddNull() {
  Separate();
  text_ += "NULL";
  return *this;
}

}  // namespace station::server::sessions
