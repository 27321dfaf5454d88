// SessionStore: the persistent record of instructors, trainees, training
// sessions and every recorded pose sample, behind a small interface so the
// station's SQLite file could be swapped for a shared database (docs/scaling.md).
#pragma once

#include <cmath>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "core/result.h"

namespace station::server::sessions {

// How the trainee's fluoroscopy monitor behaves (docs/ui.md): `kLive` draws
// the tool continuously, `kRealistic` holds the last shot like a real C-arm.
enum class SessionMode { kLive, kRealistic };
const char* ToString(SessionMode mode);
std::optional<SessionMode> ParseSessionMode(std::string_view text);

struct Instructor {
  int64_t id = 0;
  std::string name;
  std::string password_hash;  // libsodium crypto_pwhash_str (Argon2id) string
  int64_t created_us = 0;
  // May manage the accounts (GET/POST/DELETE /api/users). The first account
  // of a store is always one, and the last one cannot be removed.
  bool admin = false;
};

// A trainee, shared by every station of a centre.
struct Trainee {
  int64_t id = 0;
  std::string name;
  int64_t created_us = 0;
  int64_t sessions = 0;  // how many sessions are theirs
};

// A login token, stored only as its hash so a copy of the database does not
// hand out live sessions.
struct TokenRecord {
  std::string token_hash;  // hex SHA-256 of the token
  int64_t instructor_id = 0;
  int64_t created_us = 0;
  int64_t expires_us = 0;
};

struct SessionRecord {
  int64_t id = 0;
  int64_t trainee_id = 0;
  std::string trainee;  // the trainee's name
  std::string task;
  SessionMode mode = SessionMode::kLive;
  int64_t instructor_id = 0;
  std::string instructor;  // the instructor's name
  int64_t created_us = 0;
  std::optional<int64_t> started_us;
  std::optional<int64_t> stopped_us;
  // The set-up in force at start, so a result can be traced to what made it:
  // the calibration card and registration as JSON text ("" when none).
  std::string calibration_json;
  std::string registration_json;
  std::string initial_view;  // C-arm view shown at start ("" if unknown)
  std::string metrics_json;  // SessionMetrics as JSON, set on stop ("" before)
  int64_t sample_count = 0;
  // The station that recorded it (`--station-name`); several stations may
  // share one database.
  std::string station;
  // Samples the station could not store (a database outage longer than its
  // buffer, a full disk): a session is never half-stored silently.
  int64_t samples_lost = 0;
  // When retention deleted the samples and events (metrics are kept).
  std::optional<int64_t> samples_purged_us;
  // The target views the instructor set (TargetViewsToJson text, "" when
  // none): kept with the session so a restart before the stop keeps them.
  std::string target_views_json;
};

// Which sessions ListSessions returns; an empty field matches all.
struct SessionFilter {
  std::optional<std::string> station;
};

// One recorded pose (spec section 2 `pose`, world frame, mm). World-frame
// tip and world_from_tool rotation; `tip`/`rotation` meaningless when
// !visible.
struct Sample {
  int64_t t_us = 0;
  bool visible = false;
  double tip[3] = {0, 0, 0};
  double rotation[4] = {1, 0, 0, 0};  // w, x, y, z
  double rms_mm = 0;
  std::string cameras;  // camera names joined by ','
  std::string view;     // C-arm view the trainee was shown ("" if unknown)
  // The recorder's number for it (1, 2, ... per session; 0: none). A sample
  // whose number the session has already is not stored again, so a batch
  // retried after a commit whose answer was lost is stored once.
  int64_t seq = 0;

  // What the recorder keeps and the stores write: no NaN or infinity.
  bool AllFinite() const {
    bool finite = std::isfinite(rms_mm);
    for (double v : tip) finite = finite && std::isfinite(v);
    for (double v : rotation) finite = finite && std::isfinite(v);
    return finite;
  }
};

// A browser event of a running session (spec section 2): a C-arm view change
// or a shot in realistic mode.
enum class EventKind { kView, kShot };
struct Event {
  int64_t t_us = 0;
  EventKind kind = EventKind::kView;
  std::string view;
  int64_t seq = 0;  // as Sample::seq
};

// Thread-safe: every method may be called from any thread; reads run
// concurrently with writes (SQLite WAL, PostgreSQL MVCC). Expected failures (busy, full disk,
// constraint) come back as errors; nothing is partly written.
class SessionStore {
 public:
  virtual ~SessionStore() = default;

  // Instructors. `AddInstructor` fails if the name is taken. The account is
  // an admin when `admin` is set or when no other live account exists, so a
  // store always has one.
  virtual core::Result<int64_t> AddInstructor(const std::string& name,
                                              const std::string& password_hash, int64_t created_us,
                                              bool admin) = 0;
  core::Result<int64_t> AddInstructor(const std::string& name, const std::string& password_hash,
                                      int64_t created_us) {
    return AddInstructor(name, password_hash, created_us, false);
  }
  virtual core::Result<std::optional<Instructor>> FindInstructor(const std::string& name) = 0;
  virtual core::Result<std::optional<Instructor>> FindInstructorById(int64_t id) = 0;
  virtual core::Status UpdatePasswordHash(int64_t instructor_id,
                                          const std::string& password_hash) = 0;
  // Accounts in name order. Removed accounts are not listed or found.
  virtual core::Result<std::vector<Instructor>> ListInstructors() = 0;
  // Removes the account and its tokens; its sessions keep its name. Adding
  // the name again brings the account back with the new password. A
  // Conflict error for the last admin (nobody could manage accounts then).
  virtual core::Status RemoveInstructor(int64_t instructor_id, int64_t removed_us) = 0;

  // Trainees in name order, with their session counts.
  virtual core::Result<std::vector<Trainee>> ListTrainees() = 0;
  // NotFound for an unknown id; Conflict when another trainee has the name
  // (merge them instead).
  virtual core::Status RenameTrainee(int64_t trainee_id, const std::string& name) = 0;
  // Moves every session of `from_id` to `into_id` and deletes `from_id`, in
  // one transaction; returns how many sessions moved. NotFound for an unknown
  // id, InvalidArgument when both are the same.
  virtual core::Result<int64_t> MergeTrainees(int64_t from_id, int64_t into_id) = 0;

  // Tokens. `FindToken` returns the record whatever its expiry (the caller
  // decides); `DeleteExpiredTokens` prunes those that ended before `now_us`.
  virtual core::Status AddToken(const TokenRecord& token) = 0;
  virtual core::Result<std::optional<TokenRecord>> FindToken(const std::string& token_hash) = 0;
  virtual core::Status DeleteExpiredTokens(int64_t now_us) = 0;
  // Revokes one token (POST /api/logout); ok when it was not there.
  virtual core::Status DeleteToken(const std::string& token_hash) = 0;
  // Revokes every token of an account (a password reset).
  virtual core::Status DeleteTokensOf(int64_t instructor_id) = 0;

  // Sessions. The trainee is created on first use of the name; the session
  // is recorded as this store's station's.
  virtual core::Result<int64_t> CreateSession(const std::string& trainee, const std::string& task,
                                              SessionMode mode, int64_t instructor_id,
                                              int64_t created_us) = 0;
  virtual core::Result<std::optional<SessionRecord>> GetSession(int64_t id) = 0;
  // Newest first.
  virtual core::Result<std::vector<SessionRecord>> ListSessions(const SessionFilter& filter) = 0;
  core::Result<std::vector<SessionRecord>> ListSessions() { return ListSessions(SessionFilter{}); }
  // Fails unless the session exists and has not started.
  virtual core::Status MarkStarted(int64_t id, int64_t started_us,
                                   const std::string& calibration_json,
                                   const std::string& registration_json,
                                   const std::string& initial_view) = 0;
  // Replaces the session's target views (JSON text); fails unless the
  // session exists and has not stopped.
  virtual core::Status SetTargetViews(int64_t id, const std::string& target_views_json) = 0;
  // Fails unless the session has started and not stopped.
  virtual core::Status MarkStopped(int64_t id, int64_t stopped_us,
                                   const std::string& metrics_json) = 0;

  // Appends samples and events of a session in one transaction: all or none.
  // Those with a `seq` the session already holds are skipped (idempotent
  // retries); `sample_count` counts what was stored.
  virtual core::Status Append(int64_t session_id, std::span<const Sample> samples,
                              std::span<const Event> events) = 0;
  // In time order.
  virtual core::Result<std::vector<Sample>> LoadSamples(int64_t session_id) = 0;
  virtual core::Result<std::vector<Event>> LoadEvents(int64_t session_id) = 0;
  // Adds to the session's `samples_lost` (any state).
  virtual core::Status AddSamplesLost(int64_t session_id, int64_t count) = 0;

  // Retention: deletes the samples and events of every session (of any
  // station) stopped before `stopped_before_us`, keeping the session, its
  // metrics and sample count; returns how many sessions were purged.
  virtual core::Result<int64_t> PurgeSamples(int64_t stopped_before_us, int64_t now_us) = 0;

  // The name recorded with the sessions this store creates.
  virtual const std::string& station_name() const = 0;
  // Where the data is, for messages ("SQLite /x/station.db", a redacted URL).
  virtual std::string Describe() const = 0;
};

}  // namespace station::server::sessions
