// Live status of each calibrated camera (connection, frame rate, dropped
// frames, clock offset, markers seen), shared by the network and tracking
// threads, and the source of the `cameras` message and /api/cameras.
#pragma once

#include <cstdint>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/camera.h"
#include "core/files.h"
#include "core/protocol.h"

namespace station::server::net {

// Thread-safe. Times are steady-clock microseconds supplied by the caller.
class CameraRegistry {
 public:
  explicit CameraRegistry(std::vector<core::Camera> cameras);

  size_t size() const { return cameras_.size(); }
  const std::vector<core::Camera>& cameras() const { return cameras_; }
  std::optional<size_t> IndexOf(std::string_view name) const;

  void OnConnected(size_t camera, double fps, const std::string& agent, int64_t now_us);
  void OnDisconnected(size_t camera);
  // Counts the frame and any gap in `seq` (dropped frames at the agent).
  void OnFrame(size_t camera, const core::FrameMessage& frame, int64_t now_us);
  // Offset of the agent's clock from the server's (agent - server) and the
  // round trip of the ping that measured it.
  void OnClockOffset(size_t camera, int64_t offset_us, int64_t round_trip_us);

  core::CamerasMessage Status(int64_t now_us) const;

  // The camera's latest preview (JPEG bytes) from its agent.
  void OnPreview(size_t camera, std::string jpeg, int64_t now_us);
  // The latest preview; nullopt if none or older than 10 s.
  std::optional<std::string> Preview(size_t camera, int64_t now_us) const;
  // Whether Preview would give one (without copying the image).
  bool HasPreview(size_t camera, int64_t now_us) const;

 private:
  struct State {
    int connections = 0;
    std::string agent;
    double nominal_fps = 0;
    double fps = 0;  // measured: 1 / exponential average of capture intervals
    double mean_interval_us = 0;
    int64_t last_capture_us = INT64_MIN;
    int64_t frames = 0;
    int64_t dropped = 0;
    std::optional<int64_t> last_seq;
    int64_t last_frame_us = INT64_MIN;
    int markers_seen = 0;
    int64_t clock_offset_us = 0;
    int64_t round_trip_us = -1;
    std::string preview_jpeg;
    int64_t preview_us = INT64_MIN;
    bool PreviewFresh(int64_t now_us) const;
  };
  const std::vector<core::Camera> cameras_;
  mutable std::mutex mutex_;
  std::vector<State> states_;
};

}  // namespace station::server::net
