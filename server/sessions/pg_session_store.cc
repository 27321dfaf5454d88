// PgSessionStore: schema, migrations, the connection pool with its back-off,
// and the queries (all prepared, parameters sent apart from the SQL).
#include "server/sessions/pg_session_store.h"

#include <cmath>
#include <thread>
#include <utility>

#include "server/sessions/session_sql.h"

namespace station::server::sessions {
namespace {

std::string Str(int64_t v) { return std::to_string(v); }

SessionRecord ReadSession(const PgResult& r, int row) {
  SessionRecord s;
  s.id = r.Int(row, 0);
  s.trainee_id = r.Int(row, 1);
  s.trainee = r.Text(row, 2);
  s.task = r.Text(row, 3);
  s.mode = ParseSessionMode(r.Text(row, 4)).value_or(SessionMode::kLive);
  s.instructor_id = r.Int(row, 5);
  s.instructor = r.Text(row, 6);
  s.created_us = r.Int(row, 7);
  if (!r.IsNull(row, 8)) s.started_us = r.Int(row, 8);
  if (!r.IsNull(row, 9)) s.stopped_us = r.Int(row, 9);
  s.calibration_json = r.Text(row, 10);
  s.registration_json = r.Text(row, 11);
  s.initial_view = r.Text(row, 12);
  s.metrics_json = r.Text(row, 13);
  s.sample_count = r.Int(row, 14);
  s.station = r.Text(row, 15);
  s.samples_lost = r.Int(row, 16);
  if (!r.IsNull(row, 17)) s.samples_purged_us = r.Int(row, 17);
  s.target_views_json = r.Text(row, 18);
  return s;
}

constexpr const char* kInstructorColumns =
    "SELECT id, name, password_hash, created_us, admin FROM instructors ";

Instructor ReadInstructor(const PgResult& r, int row) {
  return Instructor{r.Int(row, 0), r.Text(row, 1), r.Text(row, 2), r.Int(row, 3), r.Bool(row, 4)};
}

std::optional<Instructor> FirstInstructor(const PgResult& r) {
  if (r.rows() == 0) return std::nullopt;
  return ReadInstructor(r, 0);
}

// The samples of a batch as one array per column, for unnest().
PgParams SampleArrays(std::span<const Sample> samples) {
  PgArrayBuilder t, visible, cameras, view, seq;
  PgArrayBuilder pose[8];  // x y z qw qx qy qz rms_mm
  for (const Sample& s : samples) {
    t.Add(s.t_us);
    visible.Add(s.visible);
    const double values[8] = {s.tip[0],      s.tip[1],      s.tip[2],      s.rotation[0],
                              s.rotation[1], s.rotation[2], s.rotation[3], s.rms_mm};
    for (int k = 0; k < 8; ++k) {
      if (s.visible) {
        pose[k].Add(values[k]);
      } else {
        pose[k].AddNull();
      }
    }
    cameras.Add(std::string_view(s.cameras));
    view.Add(std::string_view(s.view));
    if (s.seq > 0) {
      seq.Add(s.seq);
    } else {
      seq.AddNull();
    }
  }
  PgParams out = {t.Finish(), visible.Finish()};
  for (const auto& p : pose) out.push_back(p.Finish());
  out.push_back(cameras.Finish());
  out.push_back(view.Finish());
  out.push_back(seq.Finish());
  return out;
}

PgParams EventArrays(std::span<const Event> events) {
  PgArrayBuilder t, kind, view, seq;
  for (const Event& e : events) {
    t.Add(e.t_us);
    kind.Add(std::string_view(EventKindName(e.kind)));
    view.Add(std::string_view(e.view));
    if (e.seq > 0) {
      seq.Add(e.seq);
    } else {
      seq.AddNull();
    }
  }
  return {t.Finish(), kind.Finish(), view.Finish(), seq.Finish()};
}

// $1 session, $2..$13 sample columns, $14 their seq, $15..$17 events, $18
// their seq. `s` proves the session is recording and locks its row; the
// INSERTs read it, so nothing goes in otherwise. A sample's `n` is its seq,
// or (without one) numbers the session's samples in arrival order (ties of
// t_us keep it). Rows the session holds already are skipped (a retry after
// a commit whose answer was lost) and the counter adds what went in.
constexpr const char* kAppendSql = R"sql(
WITH s AS (
  SELECT id, sample_count AS base FROM sessions
  WHERE id = $1 AND started_us IS NOT NULL AND stopped_us IS NULL FOR UPDATE),
ins AS (
  INSERT INTO samples (session_id, n, t_us, visible, x, y, z, qw, qx, qy, qz, rms_mm, cameras, view)
  SELECT s.id, COALESCE(u.seq, s.base + u.ord), u.t_us, u.visible, u.x, u.y, u.z, u.qw, u.qx,
         u.qy, u.qz, u.rms_mm, u.cameras, u.view
  FROM s, unnest($2::bigint[], $3::boolean[], $4::float8[], $5::float8[], $6::float8[],
                 $7::float8[], $8::float8[], $9::float8[], $10::float8[], $11::float8[],
                 $12::text[], $13::text[], $14::bigint[])
       WITH ORDINALITY AS u(t_us, visible, x, y, z, qw, qx, qy, qz, rms_mm, cameras, view, seq, ord)
  ON CONFLICT (session_id, n) DO NOTHING
  RETURNING 1),
ev AS (
  INSERT INTO events (session_id, t_us, kind, view, seq)
  SELECT s.id, e.t_us, e.kind, e.view, e.seq
  FROM s, unnest($15::bigint[], $16::text[], $17::text[], $18::bigint[]) AS e(t_us, kind, view, seq)
  ON CONFLICT (session_id, seq) DO NOTHING
  RETURNING 1),
c AS (
  UPDATE sessions SET sample_count = sample_count + (SELECT count(*) FROM ins)
  WHERE id IN (SELECT id FROM s))
SELECT (SELECT count(*) FROM s), (SELECT count(*) FROM ins), (SELECT count(*) FROM ev)
)sql";

}  // namespace

const std::vector<std::string>& PgSchemaMigrations() {
  // Append only, as SchemaMigrations(): databases in the field are past them.
  static const std::vector<std::string> kMigrations = {
      // 0 -> 1: SQLite schema 4 in PostgreSQL types.
      R"sql(
CREATE TABLE instructors (
  id BIGINT GENERATED BY DEFAULT AS IDENTITY PRIMARY KEY,
  name TEXT NOT NULL UNIQUE,
  password_hash TEXT NOT NULL,
  created_us BIGINT NOT NULL,
  removed_us BIGINT);
CREATE TABLE trainees (
  id BIGINT GENERATED BY DEFAULT AS IDENTITY PRIMARY KEY,
  name TEXT NOT NULL UNIQUE,
  created_us BIGINT NOT NULL);
CREATE TABLE sessions (
  id BIGINT GENERATED BY DEFAULT AS IDENTITY PRIMARY KEY,
  trainee_id BIGINT NOT NULL REFERENCES trainees(id),
  instructor_id BIGINT NOT NULL REFERENCES instructors(id),
  station TEXT NOT NULL DEFAULT '',
  task TEXT NOT NULL,
  mode TEXT NOT NULL DEFAULT 'live' CHECK (mode IN ('live', 'realistic')),
  created_us BIGINT NOT NULL,
  started_us BIGINT,
  stopped_us BIGINT,
  calibration_json TEXT NOT NULL DEFAULT '',
  registration_json TEXT NOT NULL DEFAULT '',
  initial_view TEXT NOT NULL DEFAULT '',
  metrics_json TEXT,
  sample_count BIGINT NOT NULL DEFAULT 0,
  samples_lost BIGINT NOT NULL DEFAULT 0,
  samples_purged_us BIGINT);
CREATE INDEX sessions_by_station ON sessions(station, id);
CREATE INDEX sessions_by_stop ON sessions(stopped_us);
CREATE TABLE samples (
  session_id BIGINT NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
  n BIGINT NOT NULL,
  t_us BIGINT NOT NULL,
  visible BOOLEAN NOT NULL,
  x DOUBLE PRECISION, y DOUBLE PRECISION, z DOUBLE PRECISION,
  qw DOUBLE PRECISION, qx DOUBLE PRECISION, qy DOUBLE PRECISION, qz DOUBLE PRECISION,
  rms_mm DOUBLE PRECISION,
  cameras TEXT NOT NULL DEFAULT '',
  view TEXT NOT NULL DEFAULT '',
  PRIMARY KEY (session_id, n));
CREATE TABLE events (
  id BIGINT GENERATED BY DEFAULT AS IDENTITY PRIMARY KEY,
  session_id BIGINT NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
  t_us BIGINT NOT NULL,
  kind TEXT NOT NULL CHECK (kind IN ('view', 'shot')),
  view TEXT NOT NULL);
CREATE INDEX events_by_session_time ON events(session_id, t_us);
CREATE TABLE tokens (
  token_hash TEXT PRIMARY KEY,
  instructor_id BIGINT NOT NULL REFERENCES instructors(id) ON DELETE CASCADE,
  created_us BIGINT NOT NULL,
  expires_us BIGINT NOT NULL);
CREATE INDEX tokens_by_expiry ON tokens(expires_us);
)sql",
      // 1 -> 2: the admin role (as SQLite 4 -> 5).
      R"sql(
ALTER TABLE instructors ADD COLUMN admin BOOLEAN NOT NULL DEFAULT FALSE;
UPDATE instructors SET admin = TRUE
  WHERE id = (SELECT MIN(id) FROM instructors WHERE removed_us IS NULL);
)sql",
      // 2 -> 3: a retried batch is not stored twice (as SQLite 5 -> 6). A
      // sample's recorder number is its `n`, already the key; events get one.
      R"sql(
ALTER TABLE events ADD COLUMN seq BIGINT;
CREATE UNIQUE INDEX events_by_seq ON events(session_id, seq);
)sql",
      // 3 -> 4: the instructor's target views (as SQLite 6 -> 7).
      R"sql(
ALTER TABLE sessions ADD COLUMN target_views_json TEXT NOT NULL DEFAULT '';
)sql",
  };
  return kMigrations;
}

int PgLatestSchemaVersion() { return static_cast<int>(PgSchemaMigrations().size()); }

core::Status PgSessionStoreOptions::Validate() const {
  if (station_name.empty()) return core::Fail("station name must not be empty");
  if (connect_timeout_s < 1) return core::Fail("connect_timeout_s must be >= 1");
  if (min_backoff_ms < 1 || max_backoff_ms < min_backoff_ms) {
    return core::Fail("back-off must satisfy 1 <= min_backoff_ms <= max_backoff_ms");
  }
  return core::OkStatus();
}

class PgSessionStore::Lease {
 public:
  Lease(PgSessionStore* store, std::unique_ptr<PgConnection> conn)
      : store_(store), conn_(std::move(conn)) {}
  Lease(Lease&& other) noexcept = default;
  ~Lease() {
    if (conn_) store_->Release(std::move(conn_));
  }
  PgConnection* operator->() { return conn_.get(); }

 private:
  PgSessionStore* store_;
  std::unique_ptr<PgConnection> conn_;
};

PgSessionStore::PgSessionStore(std::string url, PgSessionStoreOptions options)
    : url_(std::move(url)), options_(std::move(options)) {}

PgSessionStore::~PgSessionStore() = default;

std::string PgSessionStore::Describe() const { return "PostgreSQL " + RedactPgUrl(url_); }

core::Result<PgSessionStore::Lease> PgSessionStore::Acquire() {
  {
    std::lock_guard lock(mutex_);
    if (!idle_.empty()) {
      auto conn = std::move(idle_.back());
      idle_.pop_back();
      return Lease(this, std::move(conn));
    }
    if (std::chrono::steady_clock::now() < next_connect_) {
      // The same text as the failed connect, so the recorder logs it once.
      return core::Unavailable(last_connect_error_);
    }
  }
  auto conn = PgConnection::Connect(url_, options_.connect_timeout_s);
  std::lock_guard lock(mutex_);
  if (!conn.ok()) {
    backoff_ms_ = backoff_ms_ == 0 ? options_.min_backoff_ms
                                   : std::min(2 * backoff_ms_, options_.max_backoff_ms);
    next_connect_ = std::chrono::steady_clock::now() + std::chrono::milliseconds(backoff_ms_);
    last_connect_error_ = conn.error().message;
    return conn.error();
  }
  backoff_ms_ = 0;
  next_connect_ = {};
  return Lease(this, std::move(conn).value());
}

void PgSessionStore::Release(std::unique_ptr<PgConnection> conn) {
  if (!conn->healthy()) return;  // closed; the next call opens a fresh one
  std::lock_guard lock(mutex_);
  if (idle_.size() < options_.max_idle_connections) idle_.push_back(std::move(conn));
}

core::Result<PgResult> PgSessionStore::Run(const std::string& name, const std::string& sql,
                                           const PgParams& params) {
  auto conn = Acquire();
  if (!conn.ok()) return conn.error();
  auto result = (*conn)->Prepared(name, sql, params);
  if (!result.ok() && !(*conn)->healthy()) {
    // A pooled connection may have died while idle (a database restart):
    // one retry on a fresh connection. Only reads and statements that
    // failed before running are safe to repeat, and a broken connection
    // fails a statement before it commits, except in the rare case of a
    // break during the commit itself (docs/scaling.md, outages).
    std::lock_guard lock(mutex_);
    idle_.clear();
  } else {
    return result;
  }
  auto fresh = Acquire();
  if (!fresh.ok()) return result.error();
  return (*fresh)->Prepared(name, sql, params);
}

core::Result<std::unique_ptr<PgSessionStore>> PgSessionStore::Open(
    const std::string& url, const PgSessionStoreOptions& options) {
  STATION_RETURN_IF_ERROR(options.Validate());
  if (!IsPgUrl(url)) {
    return core::Fail("database URL '" + RedactPgUrl(url) +
                      "' is not a postgresql:// URL (postgresql://user@host:port/db)");
  }
  auto conn = PgConnection::Connect(url, options.connect_timeout_s);
  if (!conn.ok()) return conn.error();
  PgConnection& db = **conn;
  const std::string where = "database " + RedactPgUrl(url);
  // Migrate in one transaction under a lock: a failure leaves the old schema,
  // and a second station starting at once waits, then sees the new version.
  STATION_RETURN_IF_ERROR(
      db.Exec("BEGIN; SELECT pg_advisory_xact_lock(7243117); "
              "CREATE TABLE IF NOT EXISTS station_schema (version INTEGER NOT NULL);"));
  auto row = db.Query("SELECT version FROM station_schema");
  if (!row.ok()) return row.error();
  const int64_t version = row->rows() == 0 ? 0 : row->Int(0, 0);
  const auto& migrations = PgSchemaMigrations();
  if (version > PgLatestSchemaVersion()) {
    (void)db.Exec("ROLLBACK");
    return core::Fail(where + " has schema version " + Str(version) + ", newer than this build's " +
                      Str(PgLatestSchemaVersion()) + "; use a newer station-server");
  }
  for (auto v = static_cast<size_t>(version); v < migrations.size(); ++v) {
    if (auto s = db.Exec(migrations[v]); !s.ok()) {
      (void)db.Exec("ROLLBACK");
      return core::Fail(where + ": migration to version " + Str(static_cast<int64_t>(v + 1)) +
                        " failed: " + s.error().message);
    }
  }
  const std::string latest = Str(PgLatestSchemaVersion());
  STATION_RETURN_IF_ERROR(db.Exec(row->rows() == 0
                                      ? "INSERT INTO station_schema VALUES (" + latest + ")"
                                      : "UPDATE station_schema SET version = " + latest));
  STATION_RETURN_IF_ERROR(db.Exec("COMMIT"));
  std::unique_ptr<PgSessionStore> store(new PgSessionStore(url, options));
  store->Release(std::move(conn).value());
  return store;
}

core::Result<int64_t> PgSessionStore::SchemaVersion() {
  auto r = Run("schema_version", "SELECT version FROM station_schema", {});
  if (!r.ok()) return r.error();
  if (r->rows() == 0) return core::Fail("no schema version recorded");
  return r->Int(0, 0);
}

core::Result<int64_t> PgSessionStore::SamplesDiskBytes() {
  auto r = Run("samples_bytes", "SELECT pg_total_relation_size('samples')", {});
  if (!r.ok()) return r.error();
  return r->Int(0, 0);
}

core::Result<int64_t> PgSessionStore::AddInstructor(const std::string& name,
                                                    const std::string& password_hash,
                                                    int64_t created_us, bool admin) {
  // A removed account of that name comes back; a live one is a conflict.
  auto r =
      Run("add_instructor",
          "INSERT INTO instructors (name, password_hash, created_us, admin) VALUES ($1, $2, "
          "$3, $4::boolean OR NOT EXISTS (SELECT 1 FROM instructors WHERE removed_us IS NULL)) "
          "ON CONFLICT (name) DO UPDATE SET password_hash = EXCLUDED.password_hash, "
          "removed_us = NULL, admin = EXCLUDED.admin WHERE instructors.removed_us IS NOT NULL "
          "RETURNING id",
          {name, password_hash, Str(created_us), std::string(admin ? "true" : "false")});
  if (!r.ok()) return r.error();
  if (r->rows() == 0) return core::Fail("instructor '" + name + "' already exists");
  return r->Int(0, 0);
}

core::Result<std::optional<Instructor>> PgSessionStore::FindInstructor(const std::string& name) {
  auto r = Run("find_instructor",
               std::string(kInstructorColumns) + "WHERE name = $1 AND removed_us IS NULL", {name});
  if (!r.ok()) return r.error();
  return FirstInstructor(*r);
}

core::Result<std::optional<Instructor>> PgSessionStore::FindInstructorById(int64_t id) {
  auto r = Run("find_instructor_id",
               std::string(kInstructorColumns) + "WHERE id = $1 AND removed_us IS NULL", {Str(id)});
  if (!r.ok()) return r.error();
  return FirstInstructor(*r);
}

core::Status PgSessionStore::UpdatePasswordHash(int64_t instructor_id,
                                                const std::string& password_hash) {
  auto r = Run("update_password",
               "UPDATE instructors SET password_hash = $2 WHERE id = $1 AND removed_us IS NULL",
               {Str(instructor_id), password_hash});
  if (!r.ok()) return r.error();
  if (r->Affected() == 0) return core::Fail("no instructor " + Str(instructor_id));
  return core::OkStatus();
}

core::Result<std::vector<Instructor>> PgSessionStore::ListInstructors() {
  auto r = Run("list_instructors",
               std::string(kInstructorColumns) + "WHERE removed_us IS NULL ORDER BY name", {});
  if (!r.ok()) return r.error();
  std::vector<Instructor> out;
  for (int i = 0; i < r->rows(); ++i) out.push_back(ReadInstructor(*r, i));
  return out;
}

core::Status PgSessionStore::RemoveInstructor(int64_t instructor_id, int64_t removed_us) {
  // The live admins are locked (FOR UPDATE) and counted after any removal
  // in flight commits, so two admins removing each other at once cannot
  // both succeed.
  auto r =
      Run("remove_instructor",
          "WITH admins AS (SELECT id FROM instructors WHERE admin AND removed_us IS NULL "
          "  FOR UPDATE), "
          "target AS (SELECT id, admin FROM instructors WHERE id = $1 AND removed_us IS NULL), "
          "gone AS (UPDATE instructors SET removed_us = $2 WHERE id IN (SELECT id FROM target "
          "  WHERE NOT admin OR (SELECT count(*) FROM admins) > 1) RETURNING id), "
          "tok AS (DELETE FROM tokens WHERE instructor_id IN (SELECT id FROM gone)) "
          "SELECT (SELECT count(*) FROM target), (SELECT count(*) FROM gone)",
          {Str(instructor_id), Str(removed_us)});
  if (!r.ok()) return r.error();
  if (r->Int(0, 0) == 0) return core::NotFound("no instructor " + Str(instructor_id));
  if (r->Int(0, 1) == 0) {
    return core::Conflict("the last admin cannot be removed; make another account admin first");
  }
  return core::OkStatus();
}

core::Result<std::vector<Trainee>> PgSessionStore::ListTrainees() {
  auto r = Run("list_trainees",
               "SELECT t.id, t.name, t.created_us, "
               "(SELECT count(*) FROM sessions s WHERE s.trainee_id = t.id) "
               "FROM trainees t ORDER BY t.name",
               {});
  if (!r.ok()) return r.error();
  std::vector<Trainee> out;
  for (int i = 0; i < r->rows(); ++i) {
    out.push_back(Trainee{r->Int(i, 0), r->Text(i, 1), r->Int(i, 2), r->Int(i, 3)});
  }
  return out;
}

core::Status PgSessionStore::RenameTrainee(int64_t trainee_id, const std::string& name) {
  if (name.empty()) return core::Fail("a trainee's name must not be empty");
  // A rename racing another to the same name fails on the UNIQUE constraint.
  auto r = Run("rename_trainee",
               "WITH taken AS (SELECT 1 FROM trainees WHERE name = $2 AND id <> $1), "
               "upd AS (UPDATE trainees SET name = $2 WHERE id = $1 "
               "  AND NOT EXISTS (SELECT 1 FROM taken) RETURNING id) "
               "SELECT (SELECT count(*) FROM trainees WHERE id = $1), "
               "(SELECT count(*) FROM taken), (SELECT count(*) FROM upd)",
               {Str(trainee_id), name});
  if (!r.ok()) return r.error();
  if (r->Int(0, 0) == 0) return core::NotFound("no trainee " + Str(trainee_id));
  if (r->Int(0, 1) > 0) {
    return core::Conflict("a trainee named '" + name + "' exists already; merge the two instead");
  }
  return core::OkStatus();
}

core::Result<int64_t> PgSessionStore::MergeTrainees(int64_t from_id, int64_t into_id) {
  if (from_id == into_id) return core::Fail("cannot merge a trainee into themselves");
  // One statement, so one transaction; both rows locked so that a rename or
  // another merge of them waits. The foreign key is checked at its end,
  // after the sessions moved.
  auto r = Run("merge_trainees",
               "WITH both_ AS (SELECT id FROM trainees WHERE id IN ($1, $2) FOR UPDATE), "
               "ok AS (SELECT 1 WHERE (SELECT count(*) FROM both_) = 2), "
               "mv AS (UPDATE sessions SET trainee_id = $2 WHERE trainee_id = $1 "
               "  AND EXISTS (SELECT 1 FROM ok) RETURNING 1), "
               "del AS (DELETE FROM trainees WHERE id = $1 AND EXISTS (SELECT 1 FROM ok) "
               "  RETURNING 1) "
               "SELECT (SELECT count(*) FROM both_), (SELECT count(*) FROM mv), "
               "(SELECT count(*) FROM del)",
               {Str(from_id), Str(into_id)});
  if (!r.ok()) return r.error();
  if (r->Int(0, 0) < 2) {
    return core::NotFound("no trainee " + Str(from_id) + " or no trainee " + Str(into_id));
  }
  return r->Int(0, 1);
}

core::Status PgSessionStore::AddToken(const TokenRecord& token) {
  auto r = Run(
      "add_token",
      "INSERT INTO tokens (token_hash, instructor_id, created_us, expires_us) "
      "VALUES ($1, $2, $3, $4)",
      {token.token_hash, Str(token.instructor_id), Str(token.created_us), Str(token.expires_us)});
  if (!r.ok()) return r.error();
  return core::OkStatus();
}

core::Result<std::optional<TokenRecord>> PgSessionStore::FindToken(const std::string& token_hash) {
  auto r = Run("find_token",
               "SELECT token_hash, instructor_id, created_us, expires_us FROM tokens "
               "WHERE token_hash = $1",
               {token_hash});
  if (!r.ok()) return r.error();
  if (r->rows() == 0) return std::optional<TokenRecord>();
  return std::optional<TokenRecord>(
      TokenRecord{r->Text(0, 0), r->Int(0, 1), r->Int(0, 2), r->Int(0, 3)});
}

core::Status PgSessionStore::DeleteExpiredTokens(int64_t now_us) {
  auto r = Run("delete_tokens", "DELETE FROM tokens WHERE expires_us <= $1", {Str(now_us)});
  if (!r.ok()) return r.error();
  return core::OkStatus();
}

core::Status PgSessionStore::DeleteToken(const std::string& token_hash) {
  auto r = Run("delete_token", "DELETE FROM tokens WHERE token_hash = $1", {token_hash});
  if (!r.ok()) return r.error();
  return core::OkStatus();
}

core::Status PgSessionStore::DeleteTokensOf(int64_t instructor_id) {
  auto r =
      Run("delete_tokens_of", "DELETE FROM tokens WHERE instructor_id = $1", {Str(instructor_id)});
  if (!r.ok()) return r.error();
  return core::OkStatus();
}

core::Result<int64_t> PgSessionStore::CreateSession(const std::string& trainee,
                                                    const std::string& task, SessionMode mode,
                                                    int64_t instructor_id, int64_t created_us) {
  // DO UPDATE (a no-op change) so that RETURNING yields the existing id too.
  auto r = Run("create_session",
               "WITH t AS (INSERT INTO trainees (name, created_us) VALUES ($1, $5) "
               "  ON CONFLICT (name) DO UPDATE SET name = EXCLUDED.name RETURNING id) "
               "INSERT INTO sessions (trainee_id, instructor_id, task, mode, created_us, station) "
               "SELECT id, $2, $3, $4, $5, $6 FROM t RETURNING id",
               {trainee, Str(instructor_id), task, std::string(ToString(mode)), Str(created_us),
                options_.station_name});
  if (!r.ok()) return core::Fail("cannot create session: " + r.error().message);
  return r->Int(0, 0);
}

core::Result<std::optional<SessionRecord>> PgSessionStore::GetSession(int64_t id) {
  auto r = Run("get_session", std::string(kSessionColumns) + "WHERE s.id = $1", {Str(id)});
  if (!r.ok()) return r.error();
  if (r->rows() == 0) return std::optional<SessionRecord>();
  return std::optional<SessionRecord>(ReadSession(*r, 0));
}

core::Result<std::vector<SessionRecord>> PgSessionStore::ListSessions(const SessionFilter& filter) {
  auto r = Run("list_sessions",
               std::string(kSessionColumns) +
                   "WHERE ($1::text IS NULL OR s.station = $1) ORDER BY s.id DESC",
               {filter.station});
  if (!r.ok()) return r.error();
  std::vector<SessionRecord> out;
  out.reserve(static_cast<size_t>(r->rows()));
  for (int i = 0; i < r->rows(); ++i) out.push_back(ReadSession(*r, i));
  return out;
}

core::Status PgSessionStore::MarkStarted(int64_t id, int64_t started_us,
                                         const std::string& calibration_json,
                                         const std::string& registration_json,
                                         const std::string& initial_view) {
  auto r = Run("mark_started",
               "UPDATE sessions SET started_us = $2, calibration_json = $3, "
               "registration_json = $4, initial_view = $5 WHERE id = $1 AND started_us IS NULL",
               {Str(id), Str(started_us), calibration_json, registration_json, initial_view});
  if (!r.ok()) return r.error();
  if (r->Affected() == 0) {
    return core::Fail("session " + Str(id) + " does not exist or was already started");
  }
  return core::OkStatus();
}

core::Status PgSessionStore::SetTargetViews(int64_t id, const std::string& target_views_json) {
  auto r = Run("set_target_views",
               "UPDATE sessions SET target_views_json = $2 WHERE id = $1 AND stopped_us IS NULL",
               {Str(id), target_views_json});
  if (!r.ok()) return r.error();
  if (r->Affected() == 0) {
    return core::Conflict("session " + Str(id) + " does not exist or is already stopped");
  }
  return core::OkStatus();
}

core::Status PgSessionStore::MarkStopped(int64_t id, int64_t stopped_us,
                                         const std::string& metrics_json) {
  auto r = Run("mark_stopped",
               "UPDATE sessions SET stopped_us = $2, metrics_json = $3 "
               "WHERE id = $1 AND started_us IS NOT NULL AND stopped_us IS NULL",
               {Str(id), Str(stopped_us), metrics_json});
  if (!r.ok()) return r.error();
  if (r->Affected() == 0) return core::Fail("session " + Str(id) + " is not recording");
  return core::OkStatus();
}

core::Status PgSessionStore::Append(int64_t session_id, std::span<const Sample> samples,
                                    std::span<const Event> events) {
  for (const Sample& s : samples) {
    if (!s.AllFinite()) return core::Fail("sample at t_us " + Str(s.t_us) + ": not finite");
  }
  PgParams params = {Str(session_id)};
  for (auto& p : SampleArrays(samples)) params.push_back(std::move(p));
  for (auto& p : EventArrays(events)) params.push_back(std::move(p));
  auto r = Run("append", kAppendSql, params);
  if (!r.ok()) return r.error();
  if (r->Int(0, 0) == 0) return core::Fail("session " + Str(session_id) + " is not recording");
  return core::OkStatus();
}

core::Result<std::vector<Sample>> PgSessionStore::LoadSamples(int64_t session_id) {
  auto r = Run("load_samples",
               "SELECT t_us, visible, x, y, z, qw, qx, qy, qz, rms_mm, cameras, view "
               "FROM samples WHERE session_id = $1 ORDER BY t_us, n",
               {Str(session_id)});
  if (!r.ok()) return r.error();
  std::vector<Sample> out(static_cast<size_t>(r->rows()));
  for (int i = 0; i < r->rows(); ++i) {
    Sample& s = out[static_cast<size_t>(i)];
    s.t_us = r->Int(i, 0);
    s.visible = r->Bool(i, 1);
    if (s.visible) {
      for (int k = 0; k < 3; ++k) s.tip[k] = r->Double(i, 2 + k);
      for (int k = 0; k < 4; ++k) s.rotation[k] = r->Double(i, 5 + k);
      s.rms_mm = r->Double(i, 9);
    }
    s.cameras = r->Text(i, 10);
    s.view = r->Text(i, 11);
  }
  return out;
}

core::Result<std::vector<Event>> PgSessionStore::LoadEvents(int64_t session_id) {
  auto r = Run("load_events",
               "SELECT t_us, kind, view FROM events WHERE session_id = $1 ORDER BY t_us, id",
               {Str(session_id)});
  if (!r.ok()) return r.error();
  std::vector<Event> out;
  for (int i = 0; i < r->rows(); ++i) {
    out.push_back(Event{r->Int(i, 0), r->Text(i, 1) == "shot" ? EventKind::kShot : EventKind::kView,
                        r->Text(i, 2)});
  }
  return out;
}

core::Status PgSessionStore::AddSamplesLost(int64_t session_id, int64_t count) {
  auto r = Run("add_lost", "UPDATE sessions SET samples_lost = samples_lost + $2 WHERE id = $1",
               {Str(session_id), Str(count)});
  if (!r.ok()) return r.error();
  if (r->Affected() == 0) return core::Fail("no session " + Str(session_id));
  return core::OkStatus();
}

core::Result<int64_t> PgSessionStore::PurgeSamples(int64_t stopped_before_us, int64_t now_us) {
  auto r = Run("purge_samples",
               "WITH p AS (UPDATE sessions SET samples_purged_us = $2 "
               "  WHERE stopped_us < $1 AND samples_purged_us IS NULL RETURNING id), "
               "ds AS (DELETE FROM samples WHERE session_id IN (SELECT id FROM p)), "
               "de AS (DELETE FROM events WHERE session_id IN (SELECT id FROM p)) "
               "SELECT count(*) FROM p",
               {Str(stopped_before_us), Str(now_us)});
  if (!r.ok()) return r.error();
  return r->Int(0, 0);
}

}  // namespace station::server::sessions
