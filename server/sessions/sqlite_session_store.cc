// SqliteSessionStore: schema, migrations and queries (all with bound
// parameters).
#include "server/sessions/sqlite_session_store.h"

#include <cmath>
#include <system_error>
#include <utility>

#include "server/sessions/session_sql.h"

namespace station::server::sessions {
namespace {

// Statements handed out by Database::Prepare keep a read snapshot open until
// reset; this resets them on every exit path.
class ResetOnExit {
 public:
  explicit ResetOnExit(Statement* stmt) : stmt_(stmt) {}
  ~ResetOnExit() { stmt_->Reset(); }
  ResetOnExit(const ResetOnExit&) = delete;
  ResetOnExit& operator=(const ResetOnExit&) = delete;

 private:
  Statement* stmt_;
};

SessionRecord ReadSession(const Statement& st) {
  SessionRecord r;
  r.id = st.Int(0);
  r.trainee_id = st.Int(1);
  r.trainee = st.Text(2);
  r.task = st.Text(3);
  r.mode = ParseSessionMode(st.Text(4)).value_or(SessionMode::kLive);
  r.instructor_id = st.Int(5);
  r.instructor = st.Text(6);
  r.created_us = st.Int(7);
  if (!st.IsNull(8)) r.started_us = st.Int(8);
  if (!st.IsNull(9)) r.stopped_us = st.Int(9);
  r.calibration_json = st.Text(10);
  r.registration_json = st.Text(11);
  r.initial_view = st.Text(12);
  r.metrics_json = st.Text(13);
  r.sample_count = st.Int(14);
  r.station = st.Text(15);
  r.samples_lost = st.Int(16);
  if (!st.IsNull(17)) r.samples_purged_us = st.Int(17);
  r.target_views_json = st.Text(18);
  return r;
}

Sample ReadSample(const Statement& q) {
  Sample s;
  s.t_us = q.Int(0);
  s.visible = q.Int(1) != 0;
  if (s.visible) {
    for (int k = 0; k < 3; ++k) s.tip[k] = q.Double(2 + k);
    for (int k = 0; k < 4; ++k) s.rotation[k] = q.Double(5 + k);
    s.rms_mm = q.Double(9);
  }
  s.cameras = q.Text(10);
  s.view = q.Text(11);
  return s;
}

constexpr const char* kInstructorColumns =
    "SELECT id, name, password_hash, created_us, admin FROM instructors ";

Instructor ReadInstructor(const Statement& st) {
  return Instructor{st.Int(0), st.Text(1), st.Text(2), st.Int(3), st.Int(4) != 0};
}

// 4 -> 5: the admin role; an existing record's oldest account is its admin,
// so somebody can manage the accounts after the upgrade.
constexpr const char* kAdminRole = R"sql(
ALTER TABLE instructors ADD COLUMN admin INTEGER NOT NULL DEFAULT 0 CHECK (admin IN (0, 1));
UPDATE instructors SET admin = 1
  WHERE id = (SELECT MIN(id) FROM instructors WHERE removed_us IS NULL);
)sql";

// 5 -> 6: the recorder's sample and event numbers, unique per session, so a
// retried batch is not stored twice.
constexpr const char* kRecorderNumbers = R"sql(
ALTER TABLE samples ADD COLUMN seq INTEGER;
CREATE UNIQUE INDEX samples_by_seq ON samples(session_id, seq) WHERE seq IS NOT NULL;
ALTER TABLE events ADD COLUMN seq INTEGER;
CREATE UNIQUE INDEX events_by_seq ON events(session_id, seq) WHERE seq IS NOT NULL;
)sql";

// 6 -> 7: the instructor's target views, kept with the session.
constexpr const char* kTargetViews = R"sql(
ALTER TABLE sessions ADD COLUMN target_views_json TEXT NOT NULL DEFAULT '';
)sql";

}  // namespace

const char* ToString(SessionMode mode) {
  return mode == SessionMode::kRealistic ? "realistic" : "live";
}

std::optional<SessionMode> ParseSessionMode(std::string_view text) {
  if (text == "live") return SessionMode::kLive;
  if (text == "realistic") return SessionMode::kRealistic;
  return std::nullopt;
}

const std::vector<std::string>& SchemaMigrations() {
  // Append only: a released migration is never edited, since databases in
  // the field are already past it.
  static const std::vector<std::string> kMigrations = {
      // 0 -> 1: accounts, trainees, sessions and their pose samples.
      R"sql(
CREATE TABLE instructors (
  id INTEGER PRIMARY KEY,
  name TEXT NOT NULL UNIQUE,
  password_hash TEXT NOT NULL,
  created_us INTEGER NOT NULL);
CREATE TABLE trainees (
  id INTEGER PRIMARY KEY,
  name TEXT NOT NULL UNIQUE,
  created_us INTEGER NOT NULL);
CREATE TABLE sessions (
  id INTEGER PRIMARY KEY,
  trainee_id INTEGER NOT NULL REFERENCES trainees(id),
  instructor_id INTEGER NOT NULL REFERENCES instructors(id),
  task TEXT NOT NULL,
  created_us INTEGER NOT NULL,
  started_us INTEGER,
  stopped_us INTEGER,
  metrics_json TEXT);
CREATE TABLE samples (
  session_id INTEGER NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
  t_us INTEGER NOT NULL,
  visible INTEGER NOT NULL,
  x REAL, y REAL, z REAL,
  qw REAL, qx REAL, qy REAL, qz REAL,
  rms_mm REAL,
  cameras TEXT NOT NULL DEFAULT '');
CREATE INDEX samples_by_session_time ON samples(session_id, t_us);
)sql",
      // 1 -> 2: session mode and set-up, the view shown per sample, browser
      // events, and a sample counter so listing sessions does not scan samples.
      R"sql(
ALTER TABLE sessions ADD COLUMN mode TEXT NOT NULL DEFAULT 'live'
  CHECK (mode IN ('live', 'realistic'));
ALTER TABLE sessions ADD COLUMN calibration_json TEXT NOT NULL DEFAULT '';
ALTER TABLE sessions ADD COLUMN registration_json TEXT NOT NULL DEFAULT '';
ALTER TABLE sessions ADD COLUMN initial_view TEXT NOT NULL DEFAULT '';
ALTER TABLE sessions ADD COLUMN sample_count INTEGER NOT NULL DEFAULT 0;
UPDATE sessions SET sample_count = (SELECT COUNT(*) FROM samples WHERE session_id = sessions.id);
ALTER TABLE samples ADD COLUMN view TEXT NOT NULL DEFAULT '';
CREATE TABLE events (
  id INTEGER PRIMARY KEY,
  session_id INTEGER NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
  t_us INTEGER NOT NULL,
  kind TEXT NOT NULL CHECK (kind IN ('view', 'shot')),
  view TEXT NOT NULL);
CREATE INDEX events_by_session_time ON events(session_id, t_us);
)sql",
      // 2 -> 3: login tokens (hashes only) with their expiry.
      R"sql(
CREATE TABLE tokens (
  token_hash TEXT PRIMARY KEY,
  instructor_id INTEGER NOT NULL REFERENCES instructors(id) ON DELETE CASCADE,
  created_us INTEGER NOT NULL,
  expires_us INTEGER NOT NULL) WITHOUT ROWID;
CREATE INDEX tokens_by_expiry ON tokens(expires_us);
)sql",
      // 3 -> 4: a centre's stations and running it: the station of each
      // session, samples lost to an outage, retention, removed accounts.
      R"sql(
ALTER TABLE sessions ADD COLUMN station TEXT NOT NULL DEFAULT '';
ALTER TABLE sessions ADD COLUMN samples_lost INTEGER NOT NULL DEFAULT 0;
ALTER TABLE sessions ADD COLUMN samples_purged_us INTEGER;
ALTER TABLE instructors ADD COLUMN removed_us INTEGER;
CREATE INDEX sessions_by_station ON sessions(station, id);
CREATE INDEX sessions_by_stop ON sessions(stopped_us);
)sql",
      kAdminRole,
      kRecorderNumbers,
      kTargetViews,
  };
  return kMigrations;
}

int LatestSchemaVersion() { return static_cast<int>(SchemaMigrations().size()); }

class SqliteSessionStore::Reader {
 public:
  Reader(SqliteSessionStore* store, std::unique_ptr<Database> db)
      : store_(store), db_(std::move(db)) {}
  Reader(Reader&& other) noexcept = default;
  ~Reader() {
    if (db_) store_->ReleaseReader(std::move(db_));
  }
  Database& operator*() { return *db_; }
  Database* operator->() { return db_.get(); }

 private:
  SqliteSessionStore* store_;
  std::unique_ptr<Database> db_;
};

std::filesystem::path SqliteSessionStore::DefaultPath(const std::filesystem::path& data_dir) {
  return data_dir / "station.db";
}

core::Result<std::unique_ptr<SqliteSessionStore>> SqliteSessionStore::Open(
    const std::filesystem::path& path, const SqliteSessionStoreOptions& options) {
  if (path.has_parent_path()) {
    std::error_code ec;
    std::filesystem::create_directories(path.parent_path(), ec);
    if (ec) {
      return core::Fail("cannot create folder '" + path.parent_path().string() +
                        "': " + ec.message());
    }
  }
  Database::Options db_options;
  db_options.busy_timeout_ms = options.busy_timeout_ms;
  db_options.synchronous_full = options.synchronous_full;
  auto db = Database::Open(path, db_options);
  if (!db.ok()) return db.error();
  Database& writer = **db;

  // Migrate in one transaction: a failure leaves the old schema untouched.
  Transaction tx(writer);
  STATION_RETURN_IF_ERROR(tx.Begin());
  auto version = writer.QueryInt("PRAGMA user_version");
  if (!version.ok()) return version.error();
  const auto& migrations = SchemaMigrations();
  if (*version > LatestSchemaVersion()) {
    return core::Fail("database '" + path.string() + "' has schema version " +
                      std::to_string(*version) + ", newer than this build's " +
                      std::to_string(LatestSchemaVersion()) + "; use a newer station-server");
  }
  for (auto v = static_cast<size_t>(*version); v < migrations.size(); ++v) {
    if (auto s = writer.Exec(migrations[v]); !s.ok()) {
      return core::Fail("database '" + path.string() + "': migration to version " +
                        std::to_string(v + 1) + " failed: " + s.error().message);
    }
  }
  if (static_cast<size_t>(*version) != migrations.size()) {
    // PRAGMA takes no bound parameters; the value is our own constant.
    STATION_RETURN_IF_ERROR(
        writer.Exec("PRAGMA user_version = " + std::to_string(migrations.size())));
  }
  if (auto fk = writer.Exec("PRAGMA foreign_key_check"); !fk.ok()) return fk.error();
  STATION_RETURN_IF_ERROR(tx.Commit());
  return std::unique_ptr<SqliteSessionStore>(
      new SqliteSessionStore(path, options, std::move(db).value()));
}

SqliteSessionStore::SqliteSessionStore(std::filesystem::path path,
                                       SqliteSessionStoreOptions options,
                                       std::unique_ptr<Database> writer)
    : path_(std::move(path)), options_(options), writer_(std::move(writer)) {}

core::Result<SqliteSessionStore::Reader> SqliteSessionStore::AcquireReader() {
  {
    std::lock_guard lock(readers_mutex_);
    if (!idle_readers_.empty()) {
      auto db = std::move(idle_readers_.back());
      idle_readers_.pop_back();
      return Reader(this, std::move(db));
    }
  }
  Database::Options db_options;
  db_options.busy_timeout_ms = options_.busy_timeout_ms;
  db_options.read_only = true;
  auto db = Database::Open(path_, db_options);
  if (!db.ok()) return db.error();
  return Reader(this, std::move(db).value());
}

void SqliteSessionStore::ReleaseReader(std::unique_ptr<Database> db) {
  std::lock_guard lock(readers_mutex_);
  if (idle_readers_.size() < options_.max_idle_readers) idle_readers_.push_back(std::move(db));
}

core::Status SqliteSessionStore::ForEachRow(const std::string& sql, const Binder& bind,
                                            const std::function<bool(const Statement&)>& on_row) {
  auto reader = AcquireReader();
  if (!reader.ok()) return reader.error();
  auto st = (*reader)->Prepare(sql);
  if (!st.ok()) return st.error();
  ResetOnExit reset(*st);
  bind(**st);
  for (;;) {
    auto row = (*st)->Step();
    if (!row.ok()) return row.error();
    if (!*row || !on_row(**st)) return core::OkStatus();
  }
}

template <typename T>
core::Result<std::vector<T>> SqliteSessionStore::ReadRows(
    const std::string& sql, const Binder& bind, const std::function<T(const Statement&)>& read) {
  std::vector<T> out;
  STATION_RETURN_IF_ERROR(ForEachRow(sql, bind, [&](const Statement& st) {
    out.push_back(read(st));
    return true;
  }));
  return out;
}

template <typename T>
core::Result<std::optional<T>> SqliteSessionStore::ReadRow(
    const std::string& sql, const Binder& bind, const std::function<T(const Statement&)>& read) {
  std::optional<T> out;
  STATION_RETURN_IF_ERROR(ForEachRow(sql, bind, [&](const Statement& st) {
    out = read(st);
    return false;  // the first row only
  }));
  return out;
}

core::Result<int64_t> SqliteSessionStore::AddInstructor(const std::string& name,
                                                        const std::string& password_hash,
                                                        int64_t created_us, bool admin) {
  std::lock_guard lock(write_mutex_);
  // A removed account of that name comes back; a live one is a conflict.
  auto st = writer_->Prepare(
      "INSERT INTO instructors (name, password_hash, created_us, admin) VALUES (?1, ?2, ?3, "
      "?4 OR NOT EXISTS (SELECT 1 FROM instructors WHERE removed_us IS NULL)) "
      "ON CONFLICT (name) DO UPDATE SET password_hash = excluded.password_hash, "
      "removed_us = NULL, admin = excluded.admin WHERE instructors.removed_us IS NOT NULL "
      "RETURNING id");
  if (!st.ok()) return st.error();
  ResetOnExit reset(*st);
  auto row = (*st)
                 ->Bind(1, name)
                 .Bind(2, password_hash)
                 .Bind(3, created_us)
                 .Bind(4, int64_t{admin ? 1 : 0})
                 .Step();
  if (!row.ok()) return row.error();
  if (!*row) return core::Fail("instructor '" + name + "' already exists");
  return (*st)->Int(0);
}

core::Result<std::optional<Instructor>> SqliteSessionStore::FindInstructor(
    const std::string& name) {
  return ReadRow<Instructor>(
      std::string(kInstructorColumns) + "WHERE name = ?1 AND removed_us IS NULL",
      [&](Statement& st) { st.Bind(1, name); }, ReadInstructor);
}

core::Result<std::optional<Instructor>> SqliteSessionStore::FindInstructorById(int64_t id) {
  return ReadRow<Instructor>(
      std::string(kInstructorColumns) + "WHERE id = ?1 AND removed_us IS NULL",
      [&](Statement& st) { st.Bind(1, id); }, ReadInstructor);
}

core::Status SqliteSessionStore::UpdatePasswordHash(int64_t instructor_id,
                                                    const std::string& password_hash) {
  std::lock_guard lock(write_mutex_);
  auto st = writer_->Prepare(
      "UPDATE instructors SET password_hash = ?2 WHERE id = ?1 AND removed_us IS NULL");
  if (!st.ok()) return st.error();
  ResetOnExit reset(*st);
  STATION_RETURN_IF_ERROR((*st)->Bind(1, instructor_id).Bind(2, password_hash).Run());
  if (writer_->Changes() == 0) return core::Fail("no instructor " + std::to_string(instructor_id));
  return core::OkStatus();
}

core::Result<std::vector<Instructor>> SqliteSessionStore::ListInstructors() {
  return ReadRows<Instructor>(
      std::string(kInstructorColumns) + "WHERE removed_us IS NULL ORDER BY name", [](Statement&) {},
      ReadInstructor);
}

core::Status SqliteSessionStore::RemoveInstructor(int64_t instructor_id, int64_t removed_us) {
  std::lock_guard lock(write_mutex_);
  Transaction tx(*writer_);
  STATION_RETURN_IF_ERROR(tx.Begin());
  // Checked in the transaction, under the write lock: no removal can race it.
  auto last = writer_->Prepare(
      "SELECT admin AND (SELECT COUNT(*) FROM instructors WHERE admin AND removed_us IS NULL) <= 1 "
      "FROM instructors WHERE id = ?1 AND removed_us IS NULL");
  if (!last.ok()) return last.error();
  {
    ResetOnExit reset(*last);
    auto row = (*last)->Bind(1, instructor_id).Step();
    if (!row.ok()) return row.error();
    if (!*row) return core::NotFound("no instructor " + std::to_string(instructor_id));
    if ((*last)->Int(0) != 0) {
      return core::Conflict("the last admin cannot be removed; make another account admin first");
    }
  }
  auto st = writer_->Prepare(
      "UPDATE instructors SET removed_us = ?2 WHERE id = ?1 AND removed_us IS NULL");
  if (!st.ok()) return st.error();
  {
    ResetOnExit reset(*st);
    STATION_RETURN_IF_ERROR((*st)->Bind(1, instructor_id).Bind(2, removed_us).Run());
    if (writer_->Changes() == 0) {
      return core::Fail("no instructor " + std::to_string(instructor_id));
    }
  }
  auto tokens = writer_->Prepare("DELETE FROM tokens WHERE instructor_id = ?1");
  if (!tokens.ok()) return tokens.error();
  {
    ResetOnExit reset(*tokens);
    STATION_RETURN_IF_ERROR((*tokens)->Bind(1, instructor_id).Run());
  }
  return tx.Commit();
}

core::Result<std::vector<Trainee>> SqliteSessionStore::ListTrainees() {
  return ReadRows<Trainee>(
      "SELECT t.id, t.name, t.created_us, "
      "(SELECT COUNT(*) FROM sessions s WHERE s.trainee_id = t.id) FROM trainees t ORDER BY t.name",
      [](Statement&) {},
      [](const Statement& st) {
        return Trainee{st.Int(0), st.Text(1), st.Int(2), st.Int(3)};
      });
}

core::Result<int64_t> SqliteSessionStore::QueryCount(const std::string& sql,
                                                     const std::vector<int64_t>& ints,
                                                     const std::string& text) {
  auto st = writer_->Prepare(sql);
  if (!st.ok()) return st.error();
  ResetOnExit reset(*st);
  for (size_t i = 0; i < ints.size(); ++i) (*st)->Bind(static_cast<int>(i + 1), ints[i]);
  if (!text.empty()) (*st)->Bind(static_cast<int>(ints.size() + 1), text);
  auto row = (*st)->Step();
  if (!row.ok()) return row.error();
  return *row ? (*st)->Int(0) : 0;
}

core::Status SqliteSessionStore::RenameTrainee(int64_t trainee_id, const std::string& name) {
  if (name.empty()) return core::Fail("a trainee's name must not be empty");
  std::lock_guard lock(write_mutex_);
  Transaction tx(*writer_);
  STATION_RETURN_IF_ERROR(tx.Begin());
  auto exists = QueryCount("SELECT COUNT(*) FROM trainees WHERE id = ?1", {trainee_id});
  if (!exists.ok()) return exists.error();
  if (*exists == 0) return core::NotFound("no trainee " + std::to_string(trainee_id));
  auto taken =
      QueryCount("SELECT COUNT(*) FROM trainees WHERE id <> ?1 AND name = ?2", {trainee_id}, name);
  if (!taken.ok()) return taken.error();
  if (*taken > 0) {
    return core::Conflict("a trainee named '" + name + "' exists already; merge the two instead");
  }
  auto st = writer_->Prepare("UPDATE trainees SET name = ?2 WHERE id = ?1");
  if (!st.ok()) return st.error();
  {
    ResetOnExit reset(*st);
    STATION_RETURN_IF_ERROR((*st)->Bind(1, trainee_id).Bind(2, name).Run());
  }
  return tx.Commit();
}

core::Result<int64_t> SqliteSessionStore::MergeTrainees(int64_t from_id, int64_t into_id) {
  if (from_id == into_id) return core::Fail("cannot merge a trainee into themselves");
  std::lock_guard lock(write_mutex_);
  Transaction tx(*writer_);
  STATION_RETURN_IF_ERROR(tx.Begin());
  for (int64_t id : {from_id, into_id}) {
    auto exists = QueryCount("SELECT COUNT(*) FROM trainees WHERE id = ?1", {id});
    if (!exists.ok()) return exists.error();
    if (*exists == 0) return core::NotFound("no trainee " + std::to_string(id));
  }
  auto move = writer_->Prepare("UPDATE sessions SET trainee_id = ?2 WHERE trainee_id = ?1");
  if (!move.ok()) return move.error();
  int64_t moved = 0;
  {
    ResetOnExit reset(*move);
    STATION_RETURN_IF_ERROR((*move)->Bind(1, from_id).Bind(2, into_id).Run());
    moved = writer_->Changes();
  }
  auto drop = writer_->Prepare("DELETE FROM trainees WHERE id = ?1");
  if (!drop.ok()) return drop.error();
  {
    ResetOnExit reset(*drop);
    STATION_RETURN_IF_ERROR((*drop)->Bind(1, from_id).Run());
  }
  STATION_RETURN_IF_ERROR(tx.Commit());
  return moved;
}

core::Status SqliteSessionStore::AddToken(const TokenRecord& token) {
  std::lock_guard lock(write_mutex_);
  auto st = writer_->Prepare(
      "INSERT INTO tokens (token_hash, instructor_id, created_us, expires_us) "
      "VALUES (?1, ?2, ?3, ?4)");
  if (!st.ok()) return st.error();
  ResetOnExit reset(*st);
  return (*st)
      ->Bind(1, token.token_hash)
      .Bind(2, token.instructor_id)
      .Bind(3, token.created_us)
      .Bind(4, token.expires_us)
      .Run();
}

core::Result<std::optional<TokenRecord>> SqliteSessionStore::FindToken(
    const std::string& token_hash) {
  return ReadRow<TokenRecord>(
      "SELECT token_hash, instructor_id, created_us, expires_us FROM tokens "
      "WHERE token_hash = ?1",
      [&](Statement& st) { st.Bind(1, token_hash); },
      [](const Statement& st) {
        return TokenRecord{st.Text(0), st.Int(1), st.Int(2), st.Int(3)};
      });
}

core::Status SqliteSessionStore::DeleteExpiredTokens(int64_t now_us) {
  std::lock_guard lock(write_mutex_);
  auto st = writer_->Prepare("DELETE FROM tokens WHERE expires_us <= ?1");
  if (!st.ok()) return st.error();
  ResetOnExit reset(*st);
  return (*st)->Bind(1, now_us).Run();
}

core::Status SqliteSessionStore::DeleteToken(const std::string& token_hash) {
  std::lock_guard lock(write_mutex_);
  auto st = writer_->Prepare("DELETE FROM tokens WHERE token_hash = ?1");
  if (!st.ok()) return st.error();
  ResetOnExit reset(*st);
  return (*st)->Bind(1, token_hash).Run();
}

core::Status SqliteSessionStore::DeleteTokensOf(int64_t instructor_id) {
  std::lock_guard lock(write_mutex_);
  auto st = writer_->Prepare("DELETE FROM tokens WHERE instructor_id = ?1");
  if (!st.ok()) return st.error();
  ResetOnExit reset(*st);
  return (*st)->Bind(1, instructor_id).Run();
}

core::Result<int64_t> SqliteSessionStore::CreateSession(const std::string& trainee,
                                                        const std::string& task, SessionMode mode,
                                                        int64_t instructor_id, int64_t created_us) {
  std::lock_guard lock(write_mutex_);
  Transaction tx(*writer_);
  STATION_RETURN_IF_ERROR(tx.Begin());
  auto add_trainee = writer_->Prepare(
      "INSERT INTO trainees (name, created_us) VALUES (?1, ?2) ON CONFLICT (name) DO NOTHING");
  if (!add_trainee.ok()) return add_trainee.error();
  {
    ResetOnExit reset(*add_trainee);
    STATION_RETURN_IF_ERROR((*add_trainee)->Bind(1, trainee).Bind(2, created_us).Run());
  }
  auto st = writer_->Prepare(
      "INSERT INTO sessions (trainee_id, instructor_id, task, mode, created_us, station) "
      "SELECT id, ?2, ?3, ?4, ?5, ?6 FROM trainees WHERE name = ?1");
  if (!st.ok()) return st.error();
  {
    ResetOnExit reset(*st);
    auto run = (*st)
                   ->Bind(1, trainee)
                   .Bind(2, instructor_id)
                   .Bind(3, task)
                   .Bind(4, std::string_view(ToString(mode)))
                   .Bind(5, created_us)
                   .Bind(6, options_.station_name)
                   .Run();
    if (!run.ok()) return core::Fail("cannot create session: " + run.error().message);
  }
  const int64_t id = writer_->LastInsertRowId();
  STATION_RETURN_IF_ERROR(tx.Commit());
  return id;
}

core::Result<std::optional<SessionRecord>> SqliteSessionStore::GetSession(int64_t id) {
  return ReadRow<SessionRecord>(
      std::string(kSessionColumns) + "WHERE s.id = ?1", [&](Statement& st) { st.Bind(1, id); },
      ReadSession);
}

core::Result<std::vector<SessionRecord>> SqliteSessionStore::ListSessions(
    const SessionFilter& filter) {
  return ReadRows<SessionRecord>(
      std::string(kSessionColumns) + "WHERE (?1 IS NULL OR s.station = ?1) ORDER BY s.id DESC",
      [&](Statement& st) {
        if (filter.station) {
          st.Bind(1, *filter.station);
        } else {
          st.BindNull(1);
        }
      },
      ReadSession);
}

core::Status SqliteSessionStore::MarkStarted(int64_t id, int64_t started_us,
                                             const std::string& calibration_json,
                                             const std::string& registration_json,
                                             const std::string& initial_view) {
  std::lock_guard lock(write_mutex_);
  auto st = writer_->Prepare(
      "UPDATE sessions SET started_us = ?2, calibration_json = ?3, registration_json = ?4, "
      "initial_view = ?5 WHERE id = ?1 AND started_us IS NULL");
  if (!st.ok()) return st.error();
  ResetOnExit reset(*st);
  STATION_RETURN_IF_ERROR((*st)
                              ->Bind(1, id)
                              .Bind(2, started_us)
                              .Bind(3, calibration_json)
                              .Bind(4, registration_json)
                              .Bind(5, initial_view)
                              .Run());
  if (writer_->Changes() == 0) {
    return core::Fail("session " + std::to_string(id) + " does not exist or was already started");
  }
  return core::OkStatus();
}

core::Status SqliteSessionStore::SetTargetViews(int64_t id, const std::string& target_views_json) {
  std::lock_guard lock(write_mutex_);
  auto st = writer_->Prepare(
      "UPDATE sessions SET target_views_json = ?2 WHERE id = ?1 AND stopped_us IS NULL");
  if (!st.ok()) return st.error();
  ResetOnExit reset(*st);
  STATION_RETURN_IF_ERROR((*st)->Bind(1, id).Bind(2, target_views_json).Run());
  if (writer_->Changes() == 0) {
    return core::Conflict("session " + std::to_string(id) +
                          " does not exist or is already stopped");
  }
  return core::OkStatus();
}

core::Status SqliteSessionStore::MarkStopped(int64_t id, int64_t stopped_us,
                                             const std::string& metrics_json) {
  std::lock_guard lock(write_mutex_);
  auto st = writer_->Prepare(
      "UPDATE sessions SET stopped_us = ?2, metrics_json = ?3 "
      "WHERE id = ?1 AND started_us IS NOT NULL AND stopped_us IS NULL");
  if (!st.ok()) return st.error();
  ResetOnExit reset(*st);
  STATION_RETURN_IF_ERROR((*st)->Bind(1, id).Bind(2, stopped_us).Bind(3, metrics_json).Run());
  if (writer_->Changes() == 0) {
    return core::Fail("session " + std::to_string(id) + " is not recording");
  }
  return core::OkStatus();
}

core::Status SqliteSessionStore::Append(int64_t session_id, std::span<const Sample> samples,
                                        std::span<const Event> events) {
  for (const Sample& s : samples) {
    if (!s.AllFinite())
      return core::Fail("sample at t_us " + std::to_string(s.t_us) + ": not finite");
  }
  std::lock_guard lock(write_mutex_);
  Transaction tx(*writer_);
  STATION_RETURN_IF_ERROR(tx.Begin());
  // Only a running session takes samples; this also proves it exists.
  auto recording = QueryCount(
      "SELECT COUNT(*) FROM sessions WHERE id = ?1 AND started_us IS NOT NULL "
      "AND stopped_us IS NULL",
      {session_id});
  if (!recording.ok()) return recording.error();
  if (*recording == 0) {
    return core::Fail("session " + std::to_string(session_id) + " is not recording");
  }
  auto stored = InsertSamples(session_id, samples);
  if (!stored.ok()) return stored.error();
  STATION_RETURN_IF_ERROR(InsertEvents(session_id, events));
  auto count =
      writer_->Prepare("UPDATE sessions SET sample_count = sample_count + ?2 WHERE id = ?1");
  if (!count.ok()) return count.error();
  {
    ResetOnExit reset(*count);
    STATION_RETURN_IF_ERROR((*count)->Bind(1, session_id).Bind(2, *stored).Run());
  }
  return tx.Commit();
}

core::Result<int64_t> SqliteSessionStore::InsertSamples(int64_t session_id,
                                                        std::span<const Sample> samples) {
  if (samples.empty()) return int64_t{0};
  // DO NOTHING applies to the (session_id, seq) index only: a sample the
  // session holds already; any other constraint still fails the batch.
  auto st = writer_->Prepare(
      "INSERT INTO samples (session_id, t_us, visible, x, y, z, qw, qx, qy, qz, rms_mm, "
      "cameras, view, seq) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14) "
      "ON CONFLICT DO NOTHING");
  if (!st.ok()) return st.error();
  int64_t stored = 0;
  for (const Sample& s : samples) {
    ResetOnExit reset(*st);
    Statement& q = **st;
    q.Bind(1, session_id).Bind(2, s.t_us).Bind(3, int64_t{s.visible ? 1 : 0});
    if (s.visible) {
      for (int k = 0; k < 3; ++k) q.Bind(4 + k, s.tip[k]);
      for (int k = 0; k < 4; ++k) q.Bind(7 + k, s.rotation[k]);
      q.Bind(11, s.rms_mm);
    } else {
      for (int k = 4; k <= 11; ++k) q.BindNull(k);
    }
    q.Bind(12, s.cameras).Bind(13, s.view);
    if (s.seq > 0) {
      q.Bind(14, s.seq);
    } else {
      q.BindNull(14);
    }
    STATION_RETURN_IF_ERROR(q.Run());
    stored += writer_->Changes();
  }
  return stored;
}

core::Status SqliteSessionStore::InsertEvents(int64_t session_id, std::span<const Event> events) {
  if (events.empty()) return core::OkStatus();
  auto st = writer_->Prepare(
      "INSERT INTO events (session_id, t_us, kind, view, seq) VALUES (?1, ?2, ?3, ?4, ?5) "
      "ON CONFLICT DO NOTHING");
  if (!st.ok()) return st.error();
  for (const Event& e : events) {
    ResetOnExit reset(*st);
    (*st)
        ->Bind(1, session_id)
        .Bind(2, e.t_us)
        .Bind(3, std::string_view(EventKindName(e.kind)))
        .Bind(4, e.view);
    if (e.seq > 0) {
      (*st)->Bind(5, e.seq);
    } else {
      (*st)->BindNull(5);
    }
    STATION_RETURN_IF_ERROR((*st)->Run());
  }
  return core::OkStatus();
}

core::Result<std::vector<Sample>> SqliteSessionStore::LoadSamples(int64_t session_id) {
  return ReadRows<Sample>(
      "SELECT t_us, visible, x, y, z, qw, qx, qy, qz, rms_mm, cameras, view FROM samples "
      "WHERE session_id = ?1 ORDER BY t_us, rowid",
      [&](Statement& st) { st.Bind(1, session_id); }, ReadSample);
}

core::Result<std::vector<Event>> SqliteSessionStore::LoadEvents(int64_t session_id) {
  return ReadRows<Event>(
      "SELECT t_us, kind, view FROM events WHERE session_id = ?1 ORDER BY t_us, id",
      [&](Statement& st) { st.Bind(1, session_id); },
      [](const Statement& st) {
        return Event{st.Int(0), st.Text(1) == "shot" ? EventKind::kShot : EventKind::kView,
                     st.Text(2)};
      });
}

core::Status SqliteSessionStore::AddSamplesLost(int64_t session_id, int64_t count) {
  std::lock_guard lock(write_mutex_);
  auto st = writer_->Prepare("UPDATE sessions SET samples_lost = samples_lost + ?2 WHERE id = ?1");
  if (!st.ok()) return st.error();
  ResetOnExit reset(*st);
  STATION_RETURN_IF_ERROR((*st)->Bind(1, session_id).Bind(2, count).Run());
  if (writer_->Changes() == 0) return core::Fail("no session " + std::to_string(session_id));
  return core::OkStatus();
}

core::Result<int64_t> SqliteSessionStore::PurgeSamples(int64_t stopped_before_us, int64_t now_us) {
  std::lock_guard lock(write_mutex_);
  Transaction tx(*writer_);
  STATION_RETURN_IF_ERROR(tx.Begin());
  // The old sessions' samples and events first, then the marks.
  static constexpr const char* kOld =
      "(SELECT id FROM sessions WHERE stopped_us < ?1 AND samples_purged_us IS NULL)";
  for (const std::string& sql : {std::string("DELETE FROM samples WHERE session_id IN ") + kOld,
                                 std::string("DELETE FROM events WHERE session_id IN ") + kOld}) {
    auto st = writer_->Prepare(sql);
    if (!st.ok()) return st.error();
    ResetOnExit reset(*st);
    STATION_RETURN_IF_ERROR((*st)->Bind(1, stopped_before_us).Run());
  }
  auto mark = writer_->Prepare(
      "UPDATE sessions SET samples_purged_us = ?2 "
      "WHERE stopped_us < ?1 AND samples_purged_us IS NULL");
  if (!mark.ok()) return mark.error();
  int64_t purged = 0;
  {
    ResetOnExit reset(*mark);
    STATION_RETURN_IF_ERROR((*mark)->Bind(1, stopped_before_us).Bind(2, now_us).Run());
    purged = writer_->Changes();
  }
  STATION_RETURN_IF_ERROR(tx.Commit());
  return purged;
}

std::string SqliteSessionStore::Describe() const { return "SQLite " + path_.string(); }

core::Status SqliteSessionStore::Backup(const std::filesystem::path& target) {
  // Under the write mutex so the copy is one consistent moment of the file.
  std::lock_guard lock(write_mutex_);
  return writer_->BackupTo(target);
}

core::Result<std::string> SqliteSessionStore::IntegrityCheck() {
  auto rows = ReadRows<std::string>(
      "PRAGMA integrity_check", [](Statement&) {},
      [](const Statement& st) { return std::string(st.Text(0)); });
  if (!rows.ok()) return rows.error();
  std::string result;
  for (const std::string& row : *rows) {
    if (!result.empty()) result += "; ";
    result += row;
  }
  return result;
}

core::Result<int64_t> SqliteSessionStore::SchemaVersion() {
  std::lock_guard lock(write_mutex_);
  return writer_->QueryInt("PRAGMA user_version");
}

}  // namespace station::server::sessions
