// Per-camera live status.
#include "server/net/camera_registry.h"

#include <climits>

namespace station::server::net {

CameraRegistry::CameraRegistry(std::vector<core::Camera> cameras)
    : cameras_(std::move(cameras)), states_(cameras_.size()) {}

std::optional<size_t> CameraRegistry::IndexOf(std::string_view name) const {
  for (size_t i = 0; i < cameras_.size(); ++i) {
    if (cameras_[i].name() == name) return i;
  }
  return std::nullopt;
}

void CameraRegistry::OnConnected(size_t camera, double fps, const std::string& agent, int64_t) {
  std::lock_guard lock(mutex_);
  State& s = states_.at(camera);
  ++s.connections;
  s.agent = agent;
  s.nominal_fps = fps;
  // A new agent restarts its sequence numbers and may run at another rate.
  s.last_seq.reset();
  s.last_capture_us = INT64_MIN;
  s.mean_interval_us = 0;
}

void CameraRegistry::OnDisconnected(size_t camera) {
  std::lock_guard lock(mutex_);
  State& s = states_.at(camera);
  if (s.connections > 0) --s.connections;
}

void CameraRegistry::OnFrame(size_t camera, const core::FrameMessage& frame, int64_t now_us) {
  std::lock_guard lock(mutex_);
  State& s = states_.at(camera);
  ++s.frames;
  if (s.last_seq && frame.seq > *s.last_seq + 1) s.dropped += frame.seq - *s.last_seq - 1;
  // Frames since the previous one (a dropped frame must not halve the rate).
  const int64_t frames_apart = s.last_seq && frame.seq > *s.last_seq ? frame.seq - *s.last_seq : 1;
  s.last_seq = frame.seq;
  // The camera's rate from its capture times (arrival bunches frames up), as
  // the mean interval: averaging 1/interval would overweight the short ones.
  if (s.last_capture_us != INT64_MIN && frame.t_us > s.last_capture_us &&
      frame.t_us - s.last_capture_us < 1'000'000) {
    const double interval =
        static_cast<double>(frame.t_us - s.last_capture_us) / static_cast<double>(frames_apart);
    // Time constant of ~30 frames: steady on screen, follows a rate change.
    s.mean_interval_us = s.mean_interval_us == 0
                             ? interval
                             : s.mean_interval_us + (interval - s.mean_interval_us) / 30.0;
    s.fps = 1e6 / s.mean_interval_us;
  }
  s.last_capture_us = frame.t_us;
  s.last_frame_us = now_us;
  s.markers_seen = static_cast<int>(frame.markers.size());
}

void CameraRegistry::OnClockOffset(size_t camera, int64_t offset_us, int64_t round_trip_us) {
  std::lock_guard lock(mutex_);
  State& s = states_.at(camera);
  s.clock_offset_us = offset_us;
  s.round_trip_us = round_trip_us;
}

core::CamerasMessage CameraRegistry::Status(int64_t now_us) const {
  std::lock_guard lock(mutex_);
  core::CamerasMessage m;
  for (size_t i = 0; i < cameras_.size(); ++i) {
    const State& s = states_[i];
    core::CameraStatus c;
    c.name = cameras_[i].name();
    c.connected = s.connections > 0;
    c.frames = s.frames;
    c.dropped_frames = s.dropped;
    c.clock_offset_us = s.clock_offset_us;
    c.markers_seen = s.markers_seen;
    c.last_frame_age_ms = s.last_frame_us == INT64_MIN ? -1 : (now_us - s.last_frame_us) / 1000;
    // A camera that stopped sending has no rate, whatever the average said.
    c.fps = c.connected && c.last_frame_age_ms >= 0 && c.last_frame_age_ms < 1000 ? s.fps : 0.0;
    m.cameras.push_back(c);
  }
  return m;
}

}  // namespace station::server::net

namespace station::server::net {

void CameraRegistry::OnPreview(size_t camera, std::string jpeg, int64_t now_us) {
  std::lock_guard lock(mutex_);
  State& s = states_.at(camera);
  s.preview_jpeg = std::move(jpeg);
  s.preview_us = now_us;
}

bool CameraRegistry::State::PreviewFresh(int64_t now_us) const {
  constexpr int64_t kPreviewMaxAgeUs = 10'000'000;  // an old image would mislead
  return !preview_jpeg.empty() && now_us - preview_us <= kPreviewMaxAgeUs;
}

std::optional<std::string> CameraRegistry::Preview(size_t camera, int64_t now_us) const {
  std::lock_guard lock(mutex_);
  const State& s = states_.at(camera);
  if (!s.PreviewFresh(now_us)) return std::nullopt;
  return s.preview_jpeg;
}

bool CameraRegistry::HasPreview(size_t camera, int64_t now_us) const {
  std::lock_guard lock(mutex_);
  return states_.at(camera).PreviewFresh(now_us);
}

}  // namespace station::server::net
