// On-site verification of a calibrated station (the thesis' chapter 5
// tests as product functions): jitter at rest, wand length error over the
// volume, repeatability of touching one point, and capture-to-pose latency,
// each with a pass/fail against a threshold, and the report as JSON (saved
// beside the calibration, shown on the dashboard). Pure: the tip paths,
// lengths and latencies are given; the recording helpers at the end make
// them from a recording.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "calib/pivot_calibration.h"
#include "calib/wand_calibration.h"
#include "core/files.h"
#include "core/protocol.h"
#include "core/result.h"
#include "core/rigid_fit.h"

namespace station::calib {

// A tracked point (the tool tip) at a capture instant.
struct TimedPoint {
  int64_t t_us = 0;
  Eigen::Vector3d p = Eigen::Vector3d::Zero();
};

// Defaults: the thesis' targets, met with margin by the simulated rig
// (docs/calibration.md, "On-site verification").
struct VerificationThresholds {
  double max_jitter_rms_mm = 0.1;
  double min_jitter_duration_s = 10.0;  // the test's length
  double max_length_abs_mean_mm = 0.3;  // |mean of triangulated - true|
  double max_length_p95_mm = 0.8;       // 95th percentile of |triangulated - true|
  double max_repeatability_mm = 0.5;    // RMS spread of the touch centres
  int min_touches = 10;
  // Capture-to-pose p95: at most one frame period of the cameras (capture
  // times are the exposure's start, and a frame is read out, or rendered,
  // before the agent sees it) plus `latency_allowance_ms` for segmenting,
  // sending and posing it. A fixed bound when max_latency_p95_ms > 0.
  double max_latency_p95_ms = 0.0;
  double latency_allowance_ms = 25.0;
  double assumed_frame_period_ms = 1000.0 / 30;  // when the recording does not tell

  // The latency bound in force for cameras of this frame period.
  double LatencyBoundMs(std::optional<double> frame_period_ms) const;
};

struct JitterResult {
  int samples = 0;
  double duration_s = 0.0;
  double rms_mm = 0.0;  // RMS distance of the tip from its mean
  double max_mm = 0.0;
};
// Needs >= 2 samples.
core::Result<JitterResult> MeasureJitter(const std::vector<TimedPoint>& tip);

struct WandLengthResult {
  int samples = 0;
  double mean_error_mm = 0.0;  // mean of (triangulated - true)
  double sd_mm = 0.0;
  double p95_abs_mm = 0.0;  // 95th percentile of |triangulated - true|
  double max_abs_mm = 0.0;
};
// Needs >= 2 lengths and true_length_mm > 0.
core::Result<WandLengthResult> MeasureWandLength(const std::vector<double>& lengths_mm,
                                                 double true_length_mm);

struct RepeatabilityOptions {
  double rest_radius_mm = 1.0;     // a rest: every sample this near the rest's mean
  double min_rest_s = 0.3;         // ... for at least this long
  double cluster_radius_mm = 5.0;  // touches of one point: centres this near each other
  int min_touches = 10;
};

struct RepeatabilityResult {
  int rests = 0;               // rest periods found
  int touches = 0;             // of them, at the touched point (the largest cluster)
  double rms_spread_mm = 0.0;  // RMS distance of the touch centres from their mean
  double max_spread_mm = 0.0;
  std::vector<Eigen::Vector3d> centres;  // of the touches
};
// The tip's rest periods are found, their centres clustered, and the
// largest cluster is the touched point. Error when it has fewer than
// options.min_touches touches (the message says how many were found).
core::Result<RepeatabilityResult> MeasureRepeatability(const std::vector<TimedPoint>& tip,
                                                       const RepeatabilityOptions& options = {});

struct LatencyResult {
  int samples = 0;
  double mean_ms = 0.0;
  double p95_ms = 0.0;
  double max_ms = 0.0;
  // The server's part of it (the instant's last frame read -> the pose:
  // PoseMessage.latency_us), when given; the rest is the cameras' (exposure,
  // read-out, segmentation, sending, and the last camera's lateness).
  std::optional<double> server_mean_ms;
  std::optional<double> server_p95_ms;
  // The cameras' frame period (the slowest one's), when known: the bound
  // allows one (VerificationThresholds::LatencyBoundMs).
  std::optional<double> frame_period_ms;
};
// Capture-to-pose latencies (each pose's production time minus its capture
// instant), and optionally the server's part of each; needs >= 1.
core::Result<LatencyResult> SummariseLatency(const std::vector<int64_t>& latencies_us,
                                             const std::vector<int64_t>& server_latencies_us = {});

// One test's verdict.
struct VerificationTest {
  std::string name;  // "jitter", "wand_length", "repeatability", "latency"
  bool run = false;  // false: no data given (the report does not pass)
  bool pass = false;
  std::string summary;  // one readable line, or why it was not run
};

struct VerificationReport {
  VerificationThresholds thresholds;
  std::optional<JitterResult> jitter;
  std::optional<WandLengthResult> wand_length;
  std::optional<RepeatabilityResult> repeatability;
  std::optional<LatencyResult> latency;
  std::vector<VerificationTest> tests;  // in the order above
  bool pass = false;                    // every test run and passed
};

// The verdicts of whatever results are given; a missing one is "not run"
// with `why_missing` (e.g. the error of its Measure call) when given.
VerificationReport BuildVerificationReport(const VerificationThresholds& thresholds,
                                           const core::Result<JitterResult>* jitter,
                                           const core::Result<WandLengthResult>* wand_length,
                                           const core::Result<RepeatabilityResult>* repeatability,
                                           const core::Result<LatencyResult>* latency);

nlohmann::json VerificationReportToJson(const VerificationReport& report);
std::string EncodeVerificationReport(const VerificationReport& report);

// ---- from recordings ----

// The tool tip at every capture instant where the tool could be fitted
// (ToolPosesFromRecording, tip = world_from_tool * tip_in_tool).
core::Result<std::vector<TimedPoint>> TipPathFromRecording(
    const std::vector<core::FrameMessage>& frames, const core::Calibration& calibration,
    const core::ToolDefinition& tool, const PivotOptions& options = {});

// The wand's length at every instant both markers are seen by >= 2 cameras
// (PairWandSamples over the calibration's cameras in the recording, each end
// triangulated from every camera that saw it). options.wand_length_mm is
// not used here (any > 0 value will do).
core::Result<std::vector<double>> WandLengthsFromRecording(
    const std::vector<core::FrameMessage>& frames, const core::Calibration& calibration,
    const WandOptions& options);

}  // namespace station::calib
