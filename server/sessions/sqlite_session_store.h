// SqliteSessionStore: the SessionStore in one SQLite file (<data>/station.db)
// in WAL mode, with an ordered list of schema migrations tracked by
// `PRAGMA user_version`.
#pragma once

#include <filesystem>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "server/sessions/session_store.h"
#include "server/sessions/sqlite_db.h"

namespace station::server::sessions {

// The schema migrations in order: entry i takes user_version i to i + 1.
// Exposed so tests can build a database of an older version.
const std::vector<std::string>& SchemaMigrations();
int LatestSchemaVersion();

struct SqliteSessionStoreOptions {
  int busy_timeout_ms = 5000;
  // fsync each commit (survives power loss, not only a process crash).
  bool synchronous_full = true;
  // Reader connections kept open for reuse; more are opened when needed.
  size_t max_idle_readers = 4;
  // Recorded with each session created (`--station-name`).
  std::string station_name = "station";
};

// Thread-safe. Writes share one connection under a mutex (SQLite has a single
// writer anyway); reads use their own pooled connections, so in WAL mode they
// neither wait for nor block the recorder.
class SqliteSessionStore final : public SessionStore {
 public:
  // Opens or creates the database at `path` and migrates it to the latest
  // schema (all in one transaction). Refuses a database from a newer build.
  static core::Result<std::unique_ptr<SqliteSessionStore>> Open(
      const std::filesystem::path& path, const SqliteSessionStoreOptions& options = {});
  // `data_dir`/station.db, creating the folder if needed.
  static std::filesystem::path DefaultPath(const std::filesystem::path& data_dir);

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

  core::Status Append(int64_t session_id, std::span<const Sample> samples,
                      std::span<const Event> events) override;
  core::Result<std::vector<Sample>> LoadSamples(int64_t session_id) override;
  core::Result<std::vector<Event>> LoadEvents(int64_t session_id) override;
  core::Status AddSamplesLost(int64_t session_id, int64_t count) override;
  core::Result<int64_t> PurgeSamples(int64_t stopped_before_us, int64_t now_us) override;
  const std::string& station_name() const override { return options_.station_name; }
  std::string Describe() const override;

  // A consistent copy of the whole database in `target` (SQLite's online
  // backup API), while the station runs. `target` is replaced.
  core::Status Backup(const std::filesystem::path& target);

  // `PRAGMA integrity_check` on a reader: "ok" when the file is sound.
  core::Result<std::string> IntegrityCheck();
  core::Result<int64_t> SchemaVersion();

 private:
  SqliteSessionStore(std::filesystem::path path, SqliteSessionStoreOptions options,
                     std::unique_ptr<Database> writer);

  // A pooled read connection, returned to the pool when released.
  class Reader;
  core::Result<Reader> AcquireReader();
  void ReleaseReader(std::unique_ptr<Database> db);
  // The first column of the first row of `sql` on the writer (0 without a
  // row), with `ints` bound to ?1.. and `text`, if not empty, after them.
  // Caller holds write_mutex_.
  // Append's stages, in its transaction: the samples not stored yet (how
  // many went in), then the events.
  core::Result<int64_t> InsertSamples(int64_t session_id, std::span<const Sample> samples);
  core::Status InsertEvents(int64_t session_id, std::span<const Event> events);
  core::Result<int64_t> QueryCount(const std::string& sql, const std::vector<int64_t>& ints,
                                   const std::string& text = "");
  // A query on a pooled reader: `bind` binds its parameters, `read` turns a
  // row into a T. ReadRows: every row, in order; ReadRow: the first, if any.
  using Binder = std::function<void(Statement&)>;
  // Calls `on_row` for each row until it returns false.
  core::Status ForEachRow(const std::string& sql, const Binder& bind,
                          const std::function<bool(const Statement&)>& on_row);
  template <typename T>
  core::Result<std::vector<T>> ReadRows(const std::string& sql, const Binder& bind,
                                        const std::function<T(const Statement&)>& read);
  template <typename T>
  core::Result<std::optional<T>> ReadRow(const std::string& sql, const Binder& bind,
                                         const std::function<T(const Statement&)>& read);

  const std::filesystem::path path_;
  const SqliteSessionStoreOptions options_;
  std::mutex write_mutex_;
  std::unique_ptr<Database> writer_;
  std::mutex readers_mutex_;
  std::vector<std::unique_ptr<Database>> idle_readers_;
};

}  // namespace station::server::sessions
