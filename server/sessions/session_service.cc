// The training-session workflow: validation, state changes and recording.
#include "server/sessions/session_service.h"

#include <spdlog/spdlog.h>

#include <utility>

#include "server/sessions/password.h"

namespace station::server::sessions {
namespace {

// A failure of the store is ours, whatever it says (500).
core::Error Internal(const core::Error& error) { return core::Internal(error.message); }
// The store's NotFound and Conflict are the caller's (404, 409); any other
// failure is ours.
core::Error PassOrInternal(const core::Error& error) {
  if (error.code == core::ErrorCode::kNotFound || error.code == core::ErrorCode::kConflict) {
    return error;
  }
  return Internal(error);
}
core::Error NotFound(int64_t id) { return core::NotFound("no session " + std::to_string(id)); }

// Free text from a browser: valid UTF-8, no control characters.
core::Status ValidateText(std::string_view what, std::string_view text, size_t max_chars,
                          bool allow_empty) {
  if (!allow_empty && text.empty()) return core::Fail(std::string(what) + " is empty");
  const int64_t length = Utf8Length(text);
  if (length < 0) return core::Fail(std::string(what) + " is not valid UTF-8");
  if (static_cast<size_t>(length) > max_chars) {
    return core::Fail(std::string(what) + " is longer than " + std::to_string(max_chars) +
                      " characters");
  }
  for (char ch : text) {
    const auto c = static_cast<unsigned char>(ch);
    if (c < 0x20 || c == 0x7F)
      return core::Fail(std::string(what) + " contains a control character");
  }
  return core::OkStatus();
}

nlohmann::json ParseStoredJson(const std::string& text) {
  if (text.empty()) return nullptr;
  auto j = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
  return j.is_discarded() ? nlohmann::json(nullptr) : j;
}

std::string JoinCameras(const std::vector<std::string>& cameras) {
  std::string out;
  for (const auto& c : cameras) {
    if (!out.empty()) out += ',';
    out += c;
  }
  return out;
}

}  // namespace

core::Status SessionServiceOptions::Validate() const {
  STATION_RETURN_IF_ERROR(recorder.Validate());
  STATION_RETURN_IF_ERROR(metrics.Validate());
  if (max_trainee_chars < 1 || max_task_chars < 1) return core::Fail("text limits must be >= 1");
  if (max_events_per_session < 1) return core::Fail("max_events_per_session must be >= 1");
  return core::OkStatus();
}

SessionService::SessionService(SessionStore& store, SetupProvider setup,
                               SessionServiceOptions options, Clock clock)
    : store_(store),
      setup_(std::move(setup)),
      options_(std::move(options)),
      clock_(std::move(clock)) {
  const auto valid = options_.Validate();
  STATION_CHECK(valid.ok(), valid.ok() ? "" : valid.error().message);
  if (auto recovered = Recover(); !recovered.ok()) {
    spdlog::error("sessions: recovery failed: {}", recovered.error().message);
  } else if (recovered.value() > 0) {
    spdlog::warn("sessions: closed {} session(s) interrupted by a crash", recovered.value());
  }
}

SessionService::~SessionService() {
  {
    std::lock_guard lock(mutex_);
    shutdown_ = true;
  }
  shutdown_cv_.notify_all();
  if (finisher_.joinable()) finisher_.join();
  if (auto id = Running()) {
    if (auto stopped = Stop(*id); !stopped.ok()) {
      spdlog::error("sessions: stopping session {} at shutdown: {}", *id, stopped.error().message);
    }
  }
}

void SessionService::SetEventListener(std::function<void(const std::string&)> listener) {
  std::lock_guard lock(mutex_);
  listener_ = std::move(listener);
}

core::Result<SessionRecord> SessionService::Create(int64_t instructor_id,
                                                   const std::string& trainee,
                                                   const std::string& task, SessionMode mode) {
  STATION_RETURN_IF_ERROR(ValidateText("trainee", trainee, options_.max_trainee_chars, false));
  STATION_RETURN_IF_ERROR(ValidateText("task", task, options_.max_task_chars, true));
  auto id = store_.CreateSession(trainee, task, mode, instructor_id, clock_());
  if (!id.ok()) return Internal(id.error());
  return Get(*id);
}

core::Result<SessionRecord> SessionService::Get(int64_t id) {
  auto session = store_.GetSession(id);
  if (!session.ok()) return Internal(session.error());
  if (!session->has_value()) return NotFound(id);
  return **session;
}

core::Result<std::vector<SessionRecord>> SessionService::List(const SessionFilter& filter) {
  auto list = store_.ListSessions(filter);
  if (!list.ok()) return Internal(list.error());
  return std::move(list).value();
}

core::Result<std::vector<Sample>> SessionService::Path(int64_t id) {
  auto session = Get(id);
  if (!session.ok()) return session.error();
  auto samples = store_.LoadSamples(id);
  if (!samples.ok()) return Internal(samples.error());
  return std::move(samples).value();
}

core::Result<std::vector<Trainee>> SessionService::Trainees() {
  auto list = store_.ListTrainees();
  if (!list.ok()) return Internal(list.error());
  return std::move(list).value();
}

core::Status SessionService::RenameTrainee(int64_t trainee_id, const std::string& name) {
  STATION_RETURN_IF_ERROR(ValidateText("trainee", name, options_.max_trainee_chars, false));
  if (auto s = store_.RenameTrainee(trainee_id, name); !s.ok()) return PassOrInternal(s.error());
  return core::OkStatus();
}

core::Result<int64_t> SessionService::MergeTrainees(int64_t from_id, int64_t into_id) {
  if (from_id == into_id) return core::Fail("cannot merge a trainee into themselves");
  auto moved = store_.MergeTrainees(from_id, into_id);
  if (!moved.ok()) return PassOrInternal(moved.error());
  return moved;
}

std::optional<int64_t> SessionService::Running() const {
  std::lock_guard lock(mutex_);
  return recorder_ ? std::optional<int64_t>(running_id_) : std::nullopt;
}

core::Result<SessionRecord> SessionService::Start(int64_t id) {
  std::lock_guard control(control_mutex_);
  auto session = Get(id);
  if (!session.ok()) return session;
  if (session->started_us) {
    return core::Conflict("session " + std::to_string(id) + " was already " +
                          (session->stopped_us ? "recorded" : "started"));
  }
  if (auto running = Running()) {
    return core::Conflict("session " + std::to_string(*running) + " is recording; stop it first");
  }
  SessionSetup setup = setup_ ? setup_() : SessionSetup{};
  std::string initial_view;
  {
    std::lock_guard lock(mutex_);
    initial_view = current_view_;
  }
  const int64_t started_us = clock_();
  if (auto s = store_.MarkStarted(id, started_us, setup.calibration_json, setup.registration_json,
                                  initial_view);
      !s.ok()) {
    return Internal(s.error());
  }
  {
    std::lock_guard lock(mutex_);
    recorder_ = std::make_shared<SampleRecorder>(store_, id, options_.recorder);
    running_id_ = id;
    // As stored by MarkStarted; replaced by the store's own copy below.
    running_session_ = *session;
    running_session_->started_us = started_us;
    running_session_->initial_view = initial_view;
    draining_ = false;
    running_targets_ = std::move(setup.targets);
    running_mode_ = session->mode;
    running_view_ = initial_view;
    running_counts_ = {};
  }
  auto started = Get(id);
  if (started.ok()) {
    std::lock_guard lock(mutex_);
    running_session_ = started.value();
  }
  if (started.ok()) Notify(started.value(), "started");
  return started;
}

core::Result<SessionRecord> SessionService::Stop(int64_t id) {
  std::lock_guard control(control_mutex_);
  std::shared_ptr<SampleRecorder> recorder;
  std::vector<Target> targets;
  SessionRecord session;
  bool running = false;
  {
    std::lock_guard lock(mutex_);
    running = recorder_ && running_id_ == id;
  }
  if (!running) {
    // 404 for an unknown session, 409 for one not recording.
    auto known = Get(id);
    if (!known.ok()) return known.error();
    return core::Conflict("session " + std::to_string(id) + " is not recording");
  }
  {
    std::lock_guard lock(mutex_);
    // The record as started: a database outage must not keep Stop from
    // taking the session out of recording.
    if (draining_) return *running_session_;  // stopping already
    recorder = recorder_;
    targets = running_targets_;
    session = *running_session_;
    // The first attempt's time stays the session's end when a retry stores it.
    if (!stopping_us_) stopping_us_ = clock_();
  }
  // Poses arriving from now on are not recorded: the recorder refuses them.
  recorder->RequestStop();
  // A healthy store flushes in one commit; a slow disk gets a few seconds
  // before the stop answers "stopping".
  const auto quick = std::chrono::milliseconds(3000);
  if (recorder->WaitStopped(quick) && recorder->FlushLostCount()) {
    auto finished = Finish(session, *stopping_us_, false, targets);
    if (finished.ok()) {
      ClearRunning();
      Notify(finished.value(), "stopped");
      return finished;
    }
    spdlog::error("session {}: the stop is not stored yet: {}", id, finished.error().message);
  }
  // The database is away: the session is "stopping" until it is back.
  spdlog::warn("session {}: stopping; {} samples wait for the database", id,
               recorder->stats().buffered);
  // A previous session's finisher ended when it released control_mutex_.
  if (finisher_.joinable()) finisher_.join();
  std::lock_guard lock(mutex_);
  draining_ = true;
  finisher_ = std::thread(&SessionService::FinishInBackground, this, recorder, session,
                          *stopping_us_, targets);
  return session;
}

bool SessionService::Stopping(int64_t id) const {
  std::lock_guard lock(mutex_);
  return draining_ && recorder_ && running_id_ == id;
}

void SessionService::ClearRunning() {
  std::lock_guard lock(mutex_);
  recorder_.reset();
  running_id_ = 0;
  running_session_.reset();
  running_targets_.clear();
  stopping_us_.reset();
  draining_ = false;
}

bool SessionService::PauseUnlessShutdown(int64_t ms) {
  std::unique_lock lock(mutex_);
  return !shutdown_cv_.wait_for(lock, std::chrono::milliseconds(ms), [&] { return shutdown_; });
}

void SessionService::FinishInBackground(std::shared_ptr<SampleRecorder> recorder,
                                        SessionRecord session, int64_t stopped_us,
                                        std::vector<Target> targets) {
  int64_t backoff_ms = 100;
  for (;;) {
    // Bounded by the recorder's drain_timeout_ms; shutdown cuts it short.
    while (!recorder->WaitStopped(std::chrono::milliseconds(backoff_ms))) {
      if (!PauseUnlessShutdown(0)) (void)recorder->Stop();
    }
    if (recorder->FlushLostCount()) {
      std::lock_guard control(control_mutex_);
      auto finished = Finish(session, stopped_us, false, targets);
      if (finished.ok()) {
        const auto stats = recorder->stats();
        spdlog::info("session {}: stopped; {} samples written, {} lost", session.id,
                     stats.samples_written, stats.samples_dropped);
        // Announced before Stopping() turns false, so whoever waits on it
        // has seen the event.
        Notify(finished.value(), "stopped");
        ClearRunning();
        return;
      }
    }
    if (!PauseUnlessShutdown(backoff_ms)) {
      // Left recording in the store: the next start's Recover closes it.
      spdlog::error("session {}: shut down before its end could be stored", session.id);
      return;
    }
    backoff_ms = std::min<int64_t>(2 * backoff_ms, 2000);
  }
}

core::Result<SessionRecord> SessionService::Finish(const SessionRecord& session, int64_t stopped_us,
                                                   bool interrupted,
                                                   const std::vector<Target>& targets) {
  auto samples = store_.LoadSamples(session.id);
  if (!samples.ok()) return Internal(samples.error());
  auto events = store_.LoadEvents(session.id);
  if (!events.ok()) return Internal(events.error());
  MetricsInput input;
  input.mode = session.mode;
  input.started_us = session.started_us.value_or(stopped_us);
  input.stopped_us = stopped_us;
  input.initial_view = session.initial_view;
  input.samples = *samples;
  input.events = *events;
  input.targets = targets;
  // Read again: the instructor may have set them after the start.
  const std::vector<TargetView> target_views = TargetViews(session.id);
  input.target_views = target_views;
  nlohmann::json metrics = MetricsToJson(ComputeMetrics(input, options_.metrics));
  if (interrupted) metrics["interrupted"] = true;
  if (auto s = store_.MarkStopped(session.id, stopped_us, metrics.dump()); !s.ok()) {
    return Internal(s.error());
  }
  return Get(session.id);
}

core::Result<int> SessionService::Recover() {
  std::lock_guard control(control_mutex_);
  auto list = store_.ListSessions();
  if (!list.ok()) return Internal(list.error());
  int closed = 0;
  for (const SessionRecord& session : *list) {
    if (!session.started_us || session.stopped_us) continue;
    // In a centre's shared database, another station's running session is
    // that station's to close ("" : recorded before stations had names).
    if (!session.station.empty() && session.station != store_.station_name()) continue;
    {
      std::lock_guard lock(mutex_);
      if (recorder_ && running_id_ == session.id) continue;
    }
    auto samples = store_.LoadSamples(session.id);
    if (!samples.ok()) return Internal(samples.error());
    const int64_t stopped_us = samples->empty()
                                   ? *session.started_us
                                   : std::max(*session.started_us, samples->back().t_us);
    auto finished = Finish(session, stopped_us, true, {});
    if (!finished.ok()) return finished.error();
    ++closed;
  }
  return closed;
}

void SessionService::OnPose(const core::PoseMessage& pose) {
  std::shared_ptr<SampleRecorder> recorder;
  Sample sample;
  {
    std::lock_guard lock(mutex_);
    if (!recorder_) return;
    recorder = recorder_;
    sample.view = current_view_;
  }
  sample.t_us = pose.t_us;
  sample.visible = pose.visible;
  if (pose.visible) {
    for (int k = 0; k < 3; ++k) sample.tip[k] = pose.tip[k];
    sample.rotation[0] = pose.rotation.w();
    sample.rotation[1] = pose.rotation.x();
    sample.rotation[2] = pose.rotation.y();
    sample.rotation[3] = pose.rotation.z();
    sample.rms_mm = pose.rms_mm;
  }
  sample.cameras = JoinCameras(pose.cameras);
  recorder->Add(std::move(sample));
}

void SessionService::OnBrowserMessage(const core::BrowserMessage& message) {
  Event event;
  event.t_us = clock_();
  std::shared_ptr<SampleRecorder> recorder;
  {
    std::lock_guard lock(mutex_);
    const auto* view = std::get_if<core::ViewMessage>(&message);
    // The angles travel in the view text (carm_views.h: "custom@23.5,-4").
    const std::string view_text = view ? CarmViewText(view->id, view->angles) : std::string();
    if (view) current_view_ = view_text;
    if (!recorder_) return;
    if (running_counts_.events >= static_cast<int64_t>(options_.max_events_per_session)) {
      // Bounded memory and metrics whatever a page sends.
      if (running_counts_.events_dropped++ == 0)
        spdlog::warn("session {}: over {} browser events; dropping the rest", running_id_,
                     options_.max_events_per_session);
      return;
    }
    ++running_counts_.events;
    if (view) {
      event.kind = EventKind::kView;
      event.view = view_text;
      // As ComputeMetrics counts: naming the view shown is no change; in live
      // mode each change is a shot.
      if (view_text != running_view_) {
        running_view_ = view_text;
        ++running_counts_.view_changes;
        if (running_mode_ == SessionMode::kLive) ++running_counts_.shots;
      }
    } else {
      event.kind = EventKind::kShot;
      const auto& shot = std::get<core::ShotMessage>(message);
      event.view = CarmViewText(shot.view, shot.angles);
      if (running_mode_ == SessionMode::kRealistic) ++running_counts_.shots;
    }
    recorder = recorder_;
  }
  recorder->AddEvent(std::move(event));
}

void SessionService::Notify(const SessionRecord& session, const char* event) {
  std::function<void(const std::string&)> listener;
  {
    std::lock_guard lock(mutex_);
    listener = listener_;
  }
  if (!listener) return;
  nlohmann::json j = ToJson(session);
  listener(core::Encode(core::SessionEventMessage{event, std::move(j)}));
}

core::Status SessionService::SetTargetViews(int64_t id, std::vector<TargetView> views) {
  auto session = Get(id);
  if (!session.ok()) return session.error();
  if (session->stopped_us) {
    return core::Conflict("session " + std::to_string(id) +
                          " is already recorded; target views are set before its stop");
  }
  // In the store, so a restart before the stop keeps them. A stop between
  // the check and the write is refused by the store (the scoring read the
  // old ones).
  if (auto s = store_.SetTargetViews(id, TargetViewsToJson(views).dump()); !s.ok()) {
    return PassOrInternal(s.error());
  }
  bool recording = false;
  {
    std::lock_guard lock(mutex_);
    recording = recorder_ && running_id_ == id;
  }
  if (!recording) return core::OkStatus();
  auto updated = Get(id);
  if (!updated.ok()) return updated.error();
  Notify(updated.value(), "target_views");
  return core::OkStatus();
}

std::vector<TargetView> SessionService::TargetViews(int64_t id) const {
  auto session = store_.GetSession(id);
  if (!session.ok() || !session->has_value()) return {};
  return TargetViewsOf(**session);
}

std::vector<TargetView> SessionService::TargetViewsOf(const SessionRecord& session) {
  if (session.target_views_json.empty()) return {};
  auto views = ParseTargetViews(ParseStoredJson(session.target_views_json));
  if (!views.ok()) {
    spdlog::error("session {}: stored target views unreadable: {}", session.id,
                  views.error().message);
    return {};
  }
  return std::move(views).value();
}

std::optional<SessionService::LiveCounts> SessionService::Live(int64_t id) const {
  std::lock_guard lock(mutex_);
  if (!recorder_ || running_id_ != id) return std::nullopt;
  LiveCounts counts = running_counts_;
  counts.recorder = recorder_->stats();
  return counts;
}

nlohmann::json SessionService::ToJsonWithLive(const SessionRecord& session, bool with_setup) const {
  nlohmann::json j = ToJson(session, with_setup);
  if (Stopping(session.id)) j["state"] = "stopping";
  if (session.started_us && !session.stopped_us) {
    if (auto live = Live(session.id)) {
      j["metrics"] = {
          {"shots", live->shots}, {"view_changes", live->view_changes}, {"partial", true}};
      // A database outage shows while it lasts: samples held, samples lost.
      j["recorder"] = {{"buffered", live->recorder.buffered},
                       {"lost", live->recorder.samples_dropped},
                       {"write_errors", live->recorder.write_errors}};
    }
  }
  return j;
}

nlohmann::json SessionService::ToJson(const SessionRecord& s, bool with_setup) {
  const char* state = !s.started_us ? "created" : !s.stopped_us ? "recording" : "stopped";
  nlohmann::json j = {{"id", s.id},
                      {"trainee", s.trainee},
                      {"task", s.task},
                      {"mode", ToString(s.mode)},
                      {"instructor", s.instructor},
                      {"state", state},
                      {"created_us", s.created_us},
                      {"started_us", nullptr},
                      {"stopped_us", nullptr},
                      {"initial_view", s.initial_view},
                      {"samples", s.sample_count},
                      {"station", s.station},
                      {"samples_lost", s.samples_lost},
                      {"samples_purged_us", nullptr},
                      {"metrics", ParseStoredJson(s.metrics_json)}};
  // As set (metrics.target_views has them scored after the stop).
  j["target_views"] = TargetViewsToJson(TargetViewsOf(s));
  if (s.samples_purged_us) j["samples_purged_us"] = *s.samples_purged_us;
  if (s.started_us) j["started_us"] = *s.started_us;
  if (s.stopped_us) j["stopped_us"] = *s.stopped_us;
  if (with_setup) {
    j["calibration"] = ParseStoredJson(s.calibration_json);
    j["registration"] = ParseStoredJson(s.registration_json);
  }
  return j;
}

}  // namespace station::server::sessions
