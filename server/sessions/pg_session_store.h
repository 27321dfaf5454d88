// PgSessionStore: the SessionStore in a PostgreSQL database shared by the
// stations of a training centre (docs/scaling.md), with its own ordered
// schema migrations recorded in table `station_schema`.
#pragma once

#include <chrono>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "server/sessions/pg_connection.h"
#include "server/sessions/session_store.h"

namespace station::server::sessions {

// PostgreSQL migrations in order: entry i takes version i to i + 1. Version 1
// holds everything SQLite schema 4 does (same tables, columns and meaning).
const std::vector<std::string>& PgSchemaMigrations();
int PgLatestSchemaVersion();

struct PgSessionStoreOptions {
  std::string station_name = "station";  // recorded with each session created
  int connect_timeout_s = 3;
  // After a failed connect no new one is tried for this long, doubling up to
  // the maximum: a database outage costs the recorder a fast error per batch
  // (it keeps the samples) rather than a connect timeout per batch.
  int64_t min_backoff_ms = 100;
  // At most this long between the database's return and the first write.
  int64_t max_backoff_ms = 1000;
  size_t max_idle_connections = 4;
  core::Status Validate() const;
};

// Thread-safe. Each call borrows a pooled connection (opening one when none
// is idle); a connection that broke is dropped, so after a database restart
// the next call reconnects. Every statement is prepared once per connection.
class PgSessionStore final : public SessionStore {
 public:
  // Connects to `url` (postgresql://user[:password]@host:port/db) and migrates
  // the schema in one transaction, under an advisory lock so that stations
  // starting together do not race. Refuses a database from a newer build.
  static core::Result<std::unique_ptr<PgSessionStore>> Open(
      const std::string& url, const PgSessionStoreOptions& options = {});
  ~PgSessionStore() override;

  using SessionStore::AddInstructor;
  core::Result<int64_t> AddInstructor(const std::string& name, const std::string& password_hash,
                                      int64_t created_us, bool admin) override;
  core::Result<std::optional<Instructor>> FindInstructor(const std::string& name) override;
  core::Result<std::optional<Instructor>> FindInstructorById(int64_t id) override;
  core::Status UpdatePasswordHash(int64_t instructor_id, const std::string& password_hash) override;
  core::Result<std::vector<Instructor>> ListInstructors() override;
  core::Status RemoveInstructor(int64_t instructor_id, int64_t removed_us) override;

  core::Result<std::vector<Trainee>> ListTrainees() override;
  core::Status RenameTrainee(int64_t trainee_id, const std::string& name) override;
  core::Result<int64_t> MergeTrainees(int64_t from_id, int64_t into_id) override;

  core::Status AddToken(const TokenRecord& token) override;
  core::Result<std::optional<TokenRecord>> FindToken(const std::string& token_hash) override;
  core::Status DeleteExpiredTokens(int64_t now_us) override;
  core::Status DeleteToken(const std::string& token_hash) override;
  core::Status DeleteTokensOf(int64_t instructor_id) override;

  core::Result<int64_t> CreateSession(const std::string& trainee, const std::string& task,
                                      SessionMode mode, int64_t instructor_id,
                                      int64_t created_us) override;
  core::Result<std::optional<SessionRecord>> GetSession(int64_t id) override;
  using SessionStore::ListSessions;
  core::Result<std::vector<SessionRecord>> ListSessions(const SessionFilter& filter) override;
  core::Status MarkStarted(int64_t id, int64_t started_us, const std::string& calibration_json,
                           const std::string& registration_json,
                           const std::string& initial_view) override;
  core::Status SetTargetViews(int64_t id, const std::string& target_views_json) override;
  core::Status MarkStopped(int64_t id, int64_t stopped_us,
                           const std::string& metrics_json) override;

  // One statement per batch: the samples and events go in as arrays through
  // unnest(), with the sample counter, so a batch is one round trip and
  // all-or-nothing.
  core::Status Append(int64_t session_id, std::span<const Sample> samples,
                      std::span<const Event> events) override;
  core::Result<std::vector<Sample>> LoadSamples(int64_t session_id) override;
  core::Result<std::vector<Event>> LoadEvents(int64_t session_id) override;
  core::Status AddSamplesLost(int64_t session_id, int64_t count) override;
  core::Result<int64_t> PurgeSamples(int64_t stopped_before_us, int64_t now_us) override;

  const std::string& station_name() const override { return options_.station_name; }
  std::string Describe() const override;
  core::Result<int64_t> SchemaVersion();
  // Bytes the samples table and its indexes take on disk (the benchmark).
  core::Result<int64_t> SamplesDiskBytes();

 private:
  PgSessionStore(std::string url, PgSessionStoreOptions options);

  // A pooled connection, returned to the pool when released unless broken.
  class Lease;
  core::Result<Lease> Acquire();
  void Release(std::unique_ptr<PgConnection> conn);
  // Runs one prepared statement on a pooled connection.
  core::Result<PgResult> Run(const std::string& name, const std::string& sql,
                             const PgParams& params);

  const std::string url_;
  const PgSessionStoreOptions options_;
  std::mutex mutex_;  // guards the pool and the back-off
  std::vector<std::unique_ptr<PgConnection>> idle_;
  std::chrono::steady_clock::time_point next_connect_{};
  int64_t backoff_ms_ = 0;
  std::string last_connect_error_;
};

}  // namespace station::server::sessions
