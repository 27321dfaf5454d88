// Set-up captures (SETUP_API.md "Captures"): records every live agent's
// frame messages into DATA/captures/<id>.jsonl (one core::Encode(FrameMessage)
// per line, what core::LoadFrameRecording and the `calib` CLI read),
// bounded in duration and bytes, with live progress; board captures collect
// full-resolution stills uploaded by the agents. One capture records at a
// time. The server reaches it through plain hooks, so it runs without one.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "core/files.h"
#include "core/protocol.h"
#include "core/result.h"
#include "server/setup/capture_progress.h"

namespace station::server::setup {

struct CaptureServiceOptions {
  std::filesystem::path data_dir;  // captures live in data_dir / "captures"
  double default_max_duration_s = 120.0;
  double max_duration_limit_s = 600.0;   // the most a request may ask for
  size_t max_bytes = size_t{256} << 20;  // per recording (the reader's limit)
  size_t max_still_bytes = size_t{16} << 20;
  // Frames waiting for the writer; beyond it frames are dropped (counted).
  size_t queue_frames = 8192;
  int64_t progress_period_ms = 500;  // live `capture` messages while recording
  int grid_cols = 8;
  int grid_rows = 6;
  double workspace_mm = 500.0;  // the cube volume_coverage refers to
  std::string agent_token;      // the still uploads' bearer token

  core::Status Validate() const;
};

// What the service asks of the server; every hook may be empty.
struct CaptureHooks {
  // The calibration in force (volume coverage), or nullopt.
  std::function<std::optional<core::Calibration>()> calibration;
  // A camera's image width and height, nullopt for an unknown camera.
  std::function<std::optional<std::pair<int, int>>(const std::string& camera)> image_size;
  // Sends a text message to the camera's agent (NotFound / Unavailable when none).
  std::function<core::Status(const std::string& camera, std::string json_text)> send_to_agent;
  // Broadcasts a text message to /ws/live clients.
  std::function<void(std::string json_text)> broadcast;
  // Clocks: steady (durations) and wall (started_utc, ids), microseconds.
  std::function<int64_t()> steady_now_us;
  std::function<int64_t()> system_now_us;
};

struct CaptureRequest {
  CaptureKind kind = CaptureKind::kWand;
  std::optional<double> max_duration_s;
  std::vector<int> ids;
  std::string label;
};
// Parses a POST /api/captures body; errors name the field.
core::Result<CaptureRequest> ParseCaptureRequest(const nlohmann::json& body);

// A capture as another module uses it (calibration jobs).
struct CaptureInfo {
  std::string id;
  CaptureKind kind = CaptureKind::kWand;
  bool recording = false;
  std::filesystem::path recording_path;                              // absolute
  std::map<std::string, std::vector<std::filesystem::path>> stills;  // by camera, absolute
  std::vector<int> ids;
  std::string label;
};

// Thread-safe. OnFrame is quick (I/O threads): it queues; a writer thread
// writes, counts and sends the progress.
class CaptureService {
 public:
  CaptureService(CaptureServiceOptions options, CaptureHooks hooks);
  ~CaptureService();  // stops a recording (stop_reason "shutdown") and the thread
  CaptureService(const CaptureService&) = delete;
  CaptureService& operator=(const CaptureService&) = delete;

  // Creates the folder, loads the index (a capture a crash left recording
  // is kept up to its last whole line, stop_reason "interrupted") and
  // starts the writer thread. Call once, before anything else.
  core::Status Open();

  // CAPTURE JSON of the new recording; Conflict while another records.
  core::Result<nlohmann::json> Start(const CaptureRequest& request);
  // Stops it (idempotent on a stopped one) once the frames received before
  // the call are written; NotFound for an unknown id.
  core::Result<nlohmann::json> Stop(const std::string& id);
  core::Result<nlohmann::json> Get(const std::string& id) const;
  nlohmann::json List() const;  // {"captures":[...]} newest first
  core::Result<CaptureInfo> Find(const std::string& id) const;

  // A valid frame of a live agent (`receipt_us` on the steady clock).
  void OnFrame(const std::string& camera, const core::FrameMessage& frame, int64_t receipt_us);
  // A pose the tracking pipeline produced, at `produced_system_us` (the
  // server's wall clock, the clock frames' t_us are on). While a capture
  // records, each visible pose's capture-to-pose latency (produced - t_us)
  // and its server part (pose.latency_us) are kept and written beside the
  // recording as <id>.latency.json (the verification's latency test).
  void OnPose(const core::PoseMessage& pose, int64_t produced_system_us);

  // Asks `camera`'s agent for a full-resolution still of board capture `id`:
  // the upload path it was told.
  core::Result<std::string> RequestStill(const std::string& id, const std::string& camera);
  // Saves an uploaded still (PNG or JPEG, checked and decoded) atomically
  // as DATA/captures/<id>/<camera>-NNNN.<png|jpg>; the file name. Errors:
  // NotFound (capture, camera), InvalidArgument (not an image of the
  // camera's size; the routes answer 422).
  core::Result<std::string> SaveStill(const std::string& id, const std::string& camera,
                                      const std::string& content_type, const std::string& body);

  const CaptureServiceOptions& options() const { return options_; }
  std::filesystem::path captures_dir() const { return options_.data_dir / "captures"; }

 private:
  struct Record;
  struct Active;
  struct QueuedFrame {
    core::FrameMessage frame;
    int64_t receipt_us = 0;
  };

  void Run();
  // False when the recording finished (a bound was reached).
  bool WriteBatch(Active& active, std::deque<QueuedFrame>& batch);
  Record* FindLocked(const std::string& id) const;
  void Finish(Active& active, const std::string& reason, const std::string& error = "");
  void SaveLatencies(const std::string& id, const std::vector<int64_t>& latencies_us,
                     const std::vector<int64_t>& server_latencies_us) const;
  void Publish(Active& active);
  void Broadcast(const nlohmann::json& capture) const;
  // Writes the index (takes mu_ for the snapshot; never call it holding mu_).
  core::Status SaveIndex() const;
  core::Status LoadIndex();
  void RecoverInterrupted(Record& record) const;
  std::string NewIdLocked(CaptureKind kind) const;
  nlohmann::json RecordJsonLocked(const Record& record) const;
  // A verification capture labelled "wand" counts wand samples (both end
  // ids in a frame), as a wand capture does.
  CaptureProgressOptions ProgressOptions(CaptureKind kind, const std::vector<int>& ids,
                                         const std::string& label) const;
  int64_t SteadyNow() const;
  int64_t SystemNow() const;

  CaptureServiceOptions options_;
  CaptureHooks hooks_;

  mutable std::mutex index_mu_;  // serialises index writes; taken before mu_
  mutable std::mutex still_mu_;  // serialises still uploads (numbering)
  mutable std::mutex mu_;
  std::condition_variable wake_;                  // the writer: frames, a stop, quit
  std::condition_variable finished_;              // Stop(): the recording closed
  std::vector<std::unique_ptr<Record>> records_;  // oldest first
  std::deque<QueuedFrame> queue_;
  std::unique_ptr<Active> active_;      // the recording; the writer thread writes its file
  std::atomic<bool> accepting_{false};  // OnFrame's quick check
  bool stop_requested_ = false;
  bool finishing_ = false;  // a stopped recording's index and message are being written
  bool quit_ = false;
  bool opened_ = false;
  std::thread writer_;
};

}  // namespace station::server::setup
