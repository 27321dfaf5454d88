// SessionService: the training-session workflow behind the REST API, free of
// HTTP: create, start (snapshot of the set-up), record live poses and browser
// events, stop (flush, metrics), list, and recovery after a crash.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "core/io/clock.h"
#include "core/protocol.h"
#include "core/result.h"
#include "server/sessions/accounts.h"
#include "server/sessions/sample_recorder.h"
#include "server/sessions/session_metrics.h"
#include "server/sessions/session_store.h"

namespace station::server::sessions {

// What is in force when a session starts, recorded with it.
struct SessionSetup {
  std::string calibration_json;   // the calibration card ("" if none)
  std::string registration_json;  // registration.json content ("" if none)
  std::vector<Target> targets;    // CT targets in the world frame (may be empty)
};
using SetupProvider = std::function<SessionSetup()>;

struct SessionServiceOptions {
  SampleRecorderOptions recorder;
  MetricsOptions metrics;
  size_t max_trainee_chars = 128;
  size_t max_task_chars = 256;
  // Browser events (view changes, shots) one session records at most; the
  // rest are dropped and counted (a shot a second for 5 h fits).
  size_t max_events_per_session = 18'000;
  core::Status Validate() const;
};

// Thread-safe. At most one session records at a time (one station, one
// tool). OnPose / OnBrowserMessage are cheap and never touch the database.
class SessionService {
 public:
  // Sessions left recording by a crash are stopped first (see Recover).
  SessionService(SessionStore& store, SetupProvider setup, SessionServiceOptions options = {},
                 Clock clock = core::SystemNowUs);
  ~SessionService();  // stops a running session

  core::Result<SessionRecord> Create(int64_t instructor_id, const std::string& trainee,
                                     const std::string& task, SessionMode mode);
  core::Result<SessionRecord> Start(int64_t id);
  // Flushes the samples, computes the metrics and stores the end. If storing
  // it fails (busy, disk full) the session stays running here, as it is in
  // the store, and a later Stop retries with the first attempt's end time.
  // When the samples cannot be written now (a database outage) the session
  // is "stopping": it takes no more poses, a background writer keeps the
  // buffer until the database returns (at most the recorder's
  // drain_timeout_ms, the rest is then recorded as samples_lost) and stores
  // the end; Stop answers at once with the session as it was started, and
  // Stopping(id) is true until then.
  core::Result<SessionRecord> Stop(int64_t id);
  bool Stopping(int64_t id) const;
  core::Result<SessionRecord> Get(int64_t id);
  core::Result<std::vector<SessionRecord>> List(const SessionFilter& filter = {});
  core::Result<std::vector<Sample>> Path(int64_t id);
  // Trainees (shared by a centre's stations): list, rename (the name is
  // checked as at create), merge `from_id` into `into_id` (returns how many
  // sessions moved).
  core::Result<std::vector<Trainee>> Trainees();
  core::Status RenameTrainee(int64_t trainee_id, const std::string& name);
  core::Result<int64_t> MergeTrainees(int64_t from_id, int64_t into_id);
  // The running session's id, if any.
  std::optional<int64_t> Running() const;
  // Fluoro shots and view changes of the running session so far, counted as
  // its metrics will count them on stop; nullopt unless `id` is recording.
  struct LiveCounts {
    int shots = 0;
    int view_changes = 0;
    int64_t events = 0;            // recorded so far
    int64_t events_dropped = 0;    // past max_events_per_session
    SampleRecorderStats recorder;  // the outage buffer and losses
  };
  std::optional<LiveCounts> Live(int64_t id) const;
  // ToJson, plus the live counts as partial metrics while it records.
  nlohmann::json ToJsonWithLive(const SessionRecord& session, bool with_setup = false) const;

  // Target views the instructor sets for a session not yet stopped (docs/
  // sessions.md); scored on stop into metrics.target_views. Stored with the
  // session (SessionStore::SetTargetViews), so they survive a restart.
  // While recording, the change is broadcast as session event
  // "target_views".
  core::Status SetTargetViews(int64_t id, std::vector<TargetView> views);
  std::vector<TargetView> TargetViews(int64_t id) const;
  // The target views stored with a session record ({} when none).
  static std::vector<TargetView> TargetViewsOf(const SessionRecord& session);

  // From the tracking thread: records the pose if a session is running.
  void OnPose(const core::PoseMessage& pose);
  // From an I/O thread: a browser's `view` or `shot`.
  void OnBrowserMessage(const core::BrowserMessage& message);

  // The encoded core::SessionEventMessage after each start and stop, for
  // broadcast to live clients.
  void SetEventListener(std::function<void(const std::string& json_text)> listener);

  // Stops sessions that were recording when the process died: stopped at
  // their last sample, metrics computed, `"interrupted": true` in them.
  // Returns how many it closed.
  core::Result<int> Recover();

  // The JSON of a session as the REST API shows it (metrics included;
  // `with_setup` adds the calibration card and registration recorded at start).
  static nlohmann::json ToJson(const SessionRecord& session, bool with_setup = false);

 private:
  core::Result<SessionRecord> Finish(const SessionRecord& session, int64_t stopped_us,
                                     bool interrupted, const std::vector<Target>& targets);
  void Notify(const SessionRecord& session, const char* event);
  // The stopping state's thread: waits for the recorder's drain, records
  // the losses, stores the end (retrying with back-off until it is stored
  // or the service shuts down).
  void FinishInBackground(std::shared_ptr<SampleRecorder> recorder, SessionRecord session,
                          int64_t stopped_us, std::vector<Target> targets);
  // Once the end is stored: no session runs any more.
  void ClearRunning();
  // Sleeps `ms` unless the service shuts down; false when it does.
  bool PauseUnlessShutdown(int64_t ms);

  SessionStore& store_;
  SetupProvider setup_;
  const SessionServiceOptions options_;
  Clock clock_;
  // Serialises Start/Stop so two requests cannot both start a session.
  std::mutex control_mutex_;
  mutable std::mutex mutex_;  // guards what the hot paths read
  std::shared_ptr<SampleRecorder> recorder_;
  int64_t running_id_ = 0;
  std::optional<SessionRecord> running_session_;  // as it was started
  bool draining_ = false;                         // the "stopping" state
  bool shutdown_ = false;
  std::condition_variable shutdown_cv_;
  std::thread finisher_;
  std::vector<Target> running_targets_;
  std::optional<int64_t> stopping_us_;  // a Stop whose end is not stored yet
  SessionMode running_mode_ = SessionMode::kLive;
  std::string running_view_;  // the view shown, for counting changes
  LiveCounts running_counts_;
  std::string current_view_;
  std::function<void(const std::string&)> listener_;
};

}  // namespace station::server::sessions
