// Drift watch: each camera's live reprojection residual of the tracked tool
// against its calibration residual, and a flag when one camera's grows (it
// was bumped). The re-solve of that camera's pose is camera_resolve.h.
#pragma once

#include <cstdint>
#include <deque>
#include <optional>
#include <string>
#include <vector>

#include "core/camera.h"
#include "core/result.h"
#include "server/tracking/pose_estimator.h"

namespace station::server::tracking {

struct DriftWatchOptions {
  // A camera drifts when the median of its live residuals over `window_s`
  // stays above max(factor x its calibration RMS, calibration RMS +
  // margin_px) for `hold_s`: a live residual is one pose's RMS over the
  // camera's views (blob noise ~0.5 px, the calibration's own error), so 3x
  // or +1.5 px is far outside it, while a 1 degree bump gives ~20 px.
  double factor = 3.0;
  double margin_px = 1.5;
  double window_s = 2.0;
  double hold_s = 3.0;
  int min_samples = 10;  // in the window, before the median counts

  core::Status Validate() const;
};

// The live residual (px) over which a camera of calibration RMS
// `calibration_rms_px` counts as drifting.
double DriftThresholdPx(double calibration_rms_px, const DriftWatchOptions& options = {});

// One camera as the watch sees it.
struct CameraDrift {
  std::string name;
  double calibration_rms_px = 0;
  double threshold_px = 0;
  double live_rms_px = 0;  // the window's median; 0 before any sample
  int samples = 0;         // in the window
  bool drifting = false;
};

// Not thread-safe: fed on the pipeline thread, read through a copy of State().
class DriftWatch {
 public:
  // `cameras` indexed as the estimator's; their rms_px is the reference.
  // Precondition: options.Validate() ok.
  explicit DriftWatch(const std::vector<core::Camera>& cameras, DriftWatchOptions options = {});

  // The per-camera residuals of one visible pose at `t_us`
  // (EstimateDetails::camera_residuals; cameras with no views are skipped).
  void Add(int64_t t_us, const std::vector<CameraResidual>& residuals);

  std::vector<CameraDrift> State() const;
  // Indices of the cameras flagged now.
  std::vector<size_t> Drifting() const;

 private:
  struct Track {
    std::deque<std::pair<int64_t, double>> window;  // (t_us, rms_px)
    std::optional<int64_t> above_since_us;
    double median_px = 0;
    bool drifting = false;
  };
  std::vector<CameraDrift> cameras_;
  std::vector<Track> tracks_;
  DriftWatchOptions options_;
};

}  // namespace station::server::tracking
