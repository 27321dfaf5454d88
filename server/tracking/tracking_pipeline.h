// The tracking thread: a bounded frame queue fed by the network (or a
// replay), the synchroniser and the pose estimator, and a sink for poses.
// Keeps all numerical work off the I/O threads.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <thread>
#include <vector>

#include "core/camera.h"
#include "core/protocol.h"
#include "core/rigid_fit.h"
#include "server/tracking/drift_watch.h"
#include "server/tracking/frame_set_tap.h"
#include "server/tracking/multi_tool_estimator.h"
#include "server/tracking/pose_estimator.h"
#include "server/tracking/synchroniser.h"

namespace station::server::tracking {

struct TrackingPipelineOptions {
  size_t queue_capacity = 4096;  // frames; the oldest is dropped when full
  SynchroniserOptions sync;
  PoseEstimatorOptions estimator;
  DriftWatchOptions drift;

  core::Status Validate() const;
};

struct TrackingPipelineStats {
  int64_t frames_in = 0;
  int64_t frames_dropped = 0;  // queue overflow
  int64_t poses_out = 0;
  int64_t poses_visible = 0;
  int64_t frames_uncalibrated = 0;  // of cameras the calibration in force lacks
  int64_t calibrations = 0;         // put in force since the start (the first counts)
  SynchroniserStats sync;           // since the last calibration was put in force
};

class TrackingPipeline {
 public:
  // Called on the pipeline thread for every pose, in capture-time order.
  using PoseSink = std::function<void(core::PoseMessage pose, const FrameSet& set)>;
  // Called on the pipeline thread when cameras start or stop drifting (a
  // calibration put in force clears every flag): every camera's state, and
  // the indices in it of the cameras whose flag changed.
  using DriftSink = std::function<void(const std::vector<CameraDrift>& state,
                                       const std::vector<size_t>& changed)>;

  // Frames name their camera by slot (TimedFrame::camera_index); camera i is
  // slot i until SetCalibration says otherwise. `cameras` may be empty (no
  // calibration yet: every frame is ignored). Precondition: options.Validate()
  // ok (checked once where the options enter, e.g.
  // StationServerOptions::Validate; not again here).
  TrackingPipeline(std::vector<core::Camera> cameras, core::ToolDefinition tool,
                   TrackingPipelineOptions options, PoseSink sink);
  ~TrackingPipeline();
  TrackingPipeline(const TrackingPipeline&) = delete;
  TrackingPipeline& operator=(const TrackingPipeline&) = delete;

  void Start();
  // Processes what is queued, flushes pending sets and joins the thread.
  void Stop();

  // Thread-safe, never blocks on the pipeline's work. Returns false when the
  // queue was full and its oldest frame was dropped to make room.
  bool Push(TimedFrame frame);
  // Thread-safe: waits for room instead of dropping (replays, which must not
  // lose frames however fast they feed).
  void PushWaiting(TimedFrame frame);
  // Thread-safe: an agent said hello for the camera; sets wait for it. `fps`:
  // the rate the agent announced (0: unknown), until its frames tell.
  void CameraConnected(size_t camera_index, double fps = 0);
  // Thread-safe: the camera's agent went away; stop waiting for it.
  void CameraLost(size_t camera_index);
  // Thread-safe: process everything queued and pending now (end of a replay).
  void Flush();
  // Thread-safe: puts a calibration in force without a restart. Frames queued
  // before it are posed with the old one; from then on cameras[i] is slot
  // slots[i], and frames of other slots are ignored. `estimator`: the gates
  // that go with this calibration (precondition: Validate() ok).
  void SetCalibration(std::vector<core::Camera> cameras, std::vector<size_t> slots,
                      PoseEstimatorOptions estimator);
  // Thread-safe: tracks this tool from the next frame set on.
  void SetTool(core::ToolDefinition tool);
  // Thread-safe: tracks these tools (one pose each per instant, spec section
  // 6) from the next frame set on. Precondition: at least one, names unique.
  void SetTools(std::vector<core::ToolDefinition> tools);

  // Before Start(): where drift changes go.
  void SetDriftSink(DriftSink sink);
  // Thread-safe: each camera of the calibration in force as the drift watch
  // sees it (fed with every visible pose's per-camera residuals; started
  // afresh by each calibration put in force).
  std::vector<CameraDrift> drift() const;
  // Thread-safe: every frame set from the next on is offered to `tap`
  // (frames named by their camera), until RemoveTap.
  void AddTap(std::shared_ptr<FrameSetTap> tap);
  void RemoveTap(const FrameSetTap* tap);

  TrackingPipelineStats stats() const;

 private:
  // What SetCalibration / SetTool put in force.
  struct Change {
    std::optional<std::vector<core::Camera>> cameras;  // with slots and estimator
    std::vector<size_t> slots;
    PoseEstimatorOptions estimator;
    std::optional<std::vector<core::ToolDefinition>> tools;
  };
  struct Item {
    enum class Kind { kFrame, kConnected, kLost, kFlush, kChange } kind;
    TimedFrame frame;
    double fps = 0;                        // kConnected: the announced rate
    std::shared_ptr<const Change> change;  // kChange
  };
  void Run();
  void Process(Item& item);
  void Emit(std::vector<FrameSet> sets);
  void Enqueue(Item item, bool* dropped);
  // On the pipeline thread: the calibrated index of a slot's camera.
  std::optional<size_t> DenseIndex(size_t slot) const;
  void Apply(const Change& change);
  // On the pipeline thread: one pose's residuals to the watch, and the sets
  // to the taps.
  void WatchDrift(const FrameSet& set, const core::PoseMessage& pose,
                  const EstimateDetails& details);
  void PublishDrift();
  void OfferToTaps(const FrameSet& set);

  TrackingPipelineOptions options_;
  PoseSink sink_;
  // Pipeline thread only: the calibration in force. The synchroniser and
  // estimator index cameras densely (0..n-1); dense_of_slot_ maps to them.
  std::optional<Synchroniser> sync_;
  std::optional<MultiToolEstimator> estimator_;
  std::vector<std::optional<size_t>> dense_of_slot_;
  std::map<size_t, double> live_slots_;  // connected cameras by slot, with the fps they announced
  std::optional<DriftWatch> drift_watch_;
  int64_t drift_published_us_ = 0;  // capture time of the last publication
  DriftSink drift_sink_;

  mutable std::mutex mutex_;
  std::condition_variable cv_;
  std::condition_variable room_cv_;
  std::deque<Item> queue_;
  bool stopping_ = false;
  TrackingPipelineStats stats_;
  std::vector<CameraDrift> drift_;  // the watch's last published state
  std::mutex taps_mutex_;
  std::vector<std::shared_ptr<FrameSetTap>> taps_;
  std::thread thread_;
};

}  // namespace station::server::tracking
