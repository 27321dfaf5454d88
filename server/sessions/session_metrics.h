// Performance metrics of a recorded training session, computed from its pose
// samples and browser events: pure functions, no I/O.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "core/result.h"
#include "server/sessions/carm_views.h"
#include "server/sessions/session_store.h"

namespace station::server::sessions {

struct MetricsOptions {
  // Samples further apart than this (or an invisible one between them) split
  // the path into segments; the gap is neither path nor visible time.
  double max_gap_s = 0.25;
  // Kinematics are computed on a uniform grid at this rate, interpolated
  // linearly from the (irregular) samples.
  double resample_hz = 100.0;
  // Zero-phase low-pass (2nd-order Butterworth run forward and backward)
  // against tracking jitter, which would otherwise inflate path length and
  // dominate jerk. 6 Hz is the usual cut-off for voluntary hand movement
  // (Winter, Biomechanics and Motor Control of Human Movement, 4th ed., 3.4).
  // 0 turns smoothing off.
  double cutoff_hz = 6.0;
  // Exposure per shot in realistic mode (a short pulsed fluoroscopy burst).
  double pulse_s = 0.2;
  // Width of the C-arm angle bands time is counted in (orbital x angular).
  double angle_band_deg = 15.0;
  core::Status Validate() const;
};

// A CT target (e.g. a marked lesion), already in the world frame.
struct Target {
  std::string name;
  Eigen::Vector3d position_in_world = Eigen::Vector3d::Zero();
};

struct TargetApproach {
  std::string name;
  double closest_mm = 0;  // smallest tip distance over visible samples
  int64_t t_us = 0;       // when it happened
};

struct MetricsInput {
  SessionMode mode = SessionMode::kLive;
  int64_t started_us = 0;
  int64_t stopped_us = 0;
  std::string initial_view;
  std::span<const Sample> samples;  // in time order
  std::span<const Event> events;    // in time order
  std::span<const Target> targets;
  std::span<const TargetView> target_views;  // set by the instructor
};

// Time and shots at one C-arm angle band: angles within band_deg / 2 of
// (orbital_deg, angular_deg).
struct AngleBand {
  double orbital_deg = 0;
  double angular_deg = 0;
  double seconds = 0;
  int64_t shots = 0;
};

struct SessionMetrics {
  double duration_s = 0;  // stop - start
  int64_t samples = 0;
  int64_t visible_samples = 0;
  double visible_time_s = 0;  // time the tool was posed (gaps over max_gap_s excluded)
  double visible_fraction = 0;
  double path_length_mm = 0;   // of the smoothed tip path
  double mean_speed_mm_s = 0;  // path length / moving time (visible segments)
  double peak_speed_mm_s = 0;
  // sqrt(integral |d3x/dt3|^2 dt / T), T the moving time (visible segments).
  double rms_jerk_mm_s3 = 0;
  // Log dimensionless jerk, -ln((T^5 / L^2) * integral |d3x/dt3|^2 dt) with T
  // the moving time and L the path length (Hogan & Sternad 2009, J Motor
  // Behavior 41(6):529-534, with the amplitude generalised to path length as
  // in Balasubramanian et al. 2012, IEEE TBME 59(8):2126-2136). Closer to zero
  // is smoother; a single minimum-jerk reach scores -ln(720) = -6.58.
  // Empty when there is no movement.
  std::optional<double> log_dimensionless_jerk;
  int64_t view_changes = 0;
  // Fluoroscopy shots: each view change in live mode, each `shot` in
  // realistic mode (spec section 2).
  int64_t shots = 0;
  // What a real C-arm would have irradiated: the whole session in live mode
  // (the image is continuous fluoroscopy), shots x pulse_s in realistic mode.
  double exposure_s = 0;
  std::map<std::string, double> time_per_view_s;  // by view id ("custom": off the presets)
  std::vector<TargetApproach> targets;
  // C-arm positions (events with angles; older clients' events carry none):
  // time and shots per angle band, orbital then angular ascending.
  double angle_band_deg = 0;
  std::vector<AngleBand> time_per_angle_band;
  int64_t carm_positions = 0;    // positions the C-arm stopped at, with angles
  int64_t non_preset_shots = 0;  // shots at a "custom" position
  std::vector<TargetViewScore> target_views;
};

// Precondition: options.Validate() ok.
SessionMetrics ComputeMetrics(const MetricsInput& input, const MetricsOptions& options = {});

nlohmann::json MetricsToJson(const SessionMetrics& metrics);

namespace internal {
// Zero-phase 2nd-order Butterworth low-pass of a uniformly sampled signal
// (forward then backward pass, odd-reflection padding): unit gain at DC, and
// a linear signal passes unchanged once the start-up transient has decayed
// inside the padding (5 / cutoff_hz seconds of it).
std::vector<double> LowPassZeroPhase(std::span<const double> x, double cutoff_hz, double sample_hz);
}  // namespace internal

}  // namespace station::server::sessions
