// SQL both session stores share: SQLite and PostgreSQL read a session row
// with the same SELECT (each store's ReadSession follows its column order)
// and store an event's kind as the same word.
#pragma once

#include "server/sessions/session_store.h"

namespace station::server::sessions {

inline constexpr const char* kSessionColumns =
    "SELECT s.id, s.trainee_id, t.name, s.task, s.mode, s.instructor_id, i.name, s.created_us, "
    "s.started_us, s.stopped_us, s.calibration_json, s.registration_json, s.initial_view, "
    "COALESCE(s.metrics_json, ''), s.sample_count, s.station, s.samples_lost, "
    "s.samples_purged_us, s.target_views_json "
    "FROM sessions s JOIN trainees t ON t.id = s.trainee_id "
    "JOIN instructors i ON i.id = s.instructor_id ";

inline const char* EventKindName(EventKind kind) {
  return kind == EventKind::kShot ? "shot" : "view";
}

}  // namespace station::server::sessions
