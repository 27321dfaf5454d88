// Groups frames from N cameras into sets taken at the same capture instant,
// pairing by capture time (never by arrival), with missing, dropped and late
// frames and free-running (unsynchronised) cameras.
#pragma once

#include <cstddef>
#include <cstdint>
#include <deque>
#include <optional>
#include <vector>

#include "core/protocol.h"
#include "core/result.h"

namespace station::server::tracking {

// One camera frame as the server received it.
struct TimedFrame {
  size_t camera_index = 0;   // index into the calibration's cameras
  core::FrameMessage frame;  // t_us: capture instant on the server's clock
  int64_t receipt_us = 0;    // steady clock when the server read it
};

// Frames of one capture instant, at most one per camera.
struct FrameSet {
  int64_t t_us = 0;             // mean capture time of the frames
  int64_t last_receipt_us = 0;  // receipt of the set's last frame (latency origin)
  std::vector<TimedFrame> frames;
};

struct SynchroniserOptions {
  // Frames whose capture times differ by at most this belong to one instant.
  // 0: half the frame period of the fastest live camera (measured from its
  // capture times, else the fps its hello announced, else `fps`): the widest
  // window that still cannot put two consecutive captures of a free-running
  // camera in one set, and wide enough that free-running cameras at that rate
  // always pair.
  int64_t window_us = 0;
  double fps = 30.0;  // nominal rate until the cameras' own rates are known
  // How long a set waits, after its first frame arrived, for a live camera
  // whose arrival delay is not known yet (its first frames), and the least
  // it may wait for any camera. 0: max(two windows, 50 ms).
  int64_t max_wait_us = 0;
  // A live camera whose arrival delay is known (how long after capture its
  // recent frames reached the server) is waited for until its frame of the
  // instant would have arrived, with this slack (or a quarter of the spread
  // of its recent delays, if larger); then it cannot contribute
  // (it dropped the frame) and the set goes out. Waits longer than
  // max_wait_us for a camera that is consistently slow (a loaded agent),
  // shorter for one that is fast.
  int64_t arrival_slack_us = 5'000;
  // A camera that sent nothing for this long no longer holds sets back.
  int64_t live_timeout_us = 1'000'000;
  size_t max_pending_sets = 64;
  // A frame this far behind the newest instant emitted (or behind its own
  // camera's newest frame) means a clock jumped, e.g. one frame stamped in
  // the future by an agent whose clock was wrong: the timeline restarts at
  // it instead of refusing every later frame as late until the clock
  // catches up. Must exceed any real arrival delay.
  int64_t max_clock_jump_us = 1'000'000;

  core::Status Validate() const;
  // For the nominal `fps` (or the fixed window), before any camera is known.
  int64_t EffectiveWindowUs() const;
  int64_t EffectiveMaxWaitUs() const;
};

struct SynchroniserStats {
  int64_t sets_emitted = 0;
  int64_t incomplete_sets = 0;   // emitted with fewer frames than cameras
  int64_t late_frames = 0;       // arrived after their instant was emitted
  int64_t duplicate_frames = 0;  // a second frame of one camera for one instant
  int64_t clock_jumps = 0;       // timeline restarts (max_clock_jump_us)
  // Sets emitted because a camera's wait ran out (rather than all cameras
  // in or proven to have nothing for the instant).
  int64_t timed_out_sets = 0;
};

// Not thread-safe: the tracking pipeline owns one and drives it from one
// thread. Times: `now_us` and `receipt_us` on one steady clock, `t_us` on the
// capture clock; the two are never mixed.
class Synchroniser {
 public:
  // Precondition: options.Validate() ok (checked where the options enter).
  Synchroniser(size_t num_cameras, SynchroniserOptions options);

  // Adds a frame and returns the sets it completes, oldest first.
  std::vector<FrameSet> Add(TimedFrame frame, int64_t now_us);
  // Returns the sets whose wait ran out by `now_us`.
  std::vector<FrameSet> Poll(int64_t now_us);
  // Emits every pending set (end of a replay, shutdown).
  std::vector<FrameSet> Flush();
  // An agent said hello for the camera: wait for it from now on. `fps` is the
  // rate it announced (0: unknown), used until its capture times tell.
  void MarkLive(size_t camera_index, int64_t now_us, double fps = 0);
  // The camera went away (agent disconnected): stop waiting for it at once.
  void MarkLost(size_t camera_index);
  // The wait that goes with a window: two windows, at least 50 ms.
  static int64_t MaxWaitForWindowUs(int64_t window_us);
  // Steady time at which Poll next has work; INT64_MAX if nothing is pending.
  int64_t NextDeadlineUs() const;

  size_t pending() const { return pending_.size(); }
  const SynchroniserStats& stats() const { return stats_; }
  const SynchroniserOptions& options() const { return options_; }
  // The pairing window and set wait in force now.
  int64_t window_us() const { return window_us_; }
  int64_t max_wait_us() const { return max_wait_us_; }
  // A camera's frame period: measured, announced or nominal.
  int64_t FramePeriodUs(size_t camera_index) const;
  // How late a camera's frames reach the server: the largest of its
  // recent (receipt - capture time), on the two clocks (so only compared
  // with the same camera's); nullopt until a few frames came.
  std::optional<int64_t> ArrivalDelayUs(size_t camera_index) const;

 private:
  struct Pending {
    int64_t anchor_t_us;  // capture time of its first frame
    int64_t first_receipt_us;
    std::vector<TimedFrame> frames;
    bool Has(size_t camera) const;
  };
  bool Ready(const Pending& p, int64_t now_us) const;
  // Steady time until which `p` waits for `camera` (missing from it, live).
  int64_t GiveUpUs(const Pending& p, size_t camera) const;
  // Whether `camera` may still send a frame of `p`'s instant.
  bool MayContribute(const Pending& p, size_t camera, int64_t now_us) const;
  void NoteArrival(size_t camera, int64_t delay_us);
  void EmitReady(int64_t now_us, std::vector<FrameSet>& out);
  FrameSet Close(Pending p);
  bool Live(size_t camera, int64_t now_us) const;
  void NoteCaptureTime(size_t camera, int64_t t_us);
  void UpdateWindow(int64_t now_us);
  void RecoverFromJump(size_t camera, int64_t t_us);

  // Recent capture-time intervals of one camera; their lower third is its
  // period (robust to dropped frames, which lengthen intervals, even to
  // most of them dropped).
  struct Rate {
    static constexpr size_t kIntervals = 9;
    int64_t announced_period_us = 0;  // from hello; 0: unknown
    int64_t intervals[kIntervals] = {};
    size_t count = 0;  // intervals recorded (saturates at kIntervals)
    size_t next = 0;
    int64_t measured_period_us = 0;  // PeriodUs(), kept as they come; 0: unknown
    int64_t PeriodUs() const;
  };
  // Recent arrival delays of one camera (receipt_us - t_us): the largest is
  // how late its frame of an instant may come, their spread sets the slack.
  struct Arrival {
    static constexpr size_t kDelays = 32;
    static constexpr size_t kMinDelays = 3;
    int64_t delays[kDelays] = {};
    size_t count = 0;
    size_t next = 0;
    int64_t high_us = 0;    // valid once count >= kMinDelays
    int64_t spread_us = 0;  // largest - smallest
    void Update();
  };

  size_t num_cameras_;
  SynchroniserOptions options_;
  int64_t window_us_;
  int64_t max_wait_us_;
  std::deque<Pending> pending_;           // sorted by anchor_t_us
  std::vector<int64_t> last_receipt_us_;  // per camera; INT64_MIN: never / lost
  std::vector<int64_t> latest_t_us_;      // per camera: newest capture time seen
  std::vector<Rate> rates_;               // per camera
  std::vector<Arrival> arrivals_;         // per camera
  bool emitted_any_ = false;
  int64_t last_emitted_t_us_ = 0;
  SynchroniserStats stats_;
};

}  // namespace station::server::tracking
