// One-pass colour-marker segmentation: label every pixel for all marker
// colours with a lookup table, find connected components on run-lengths,
// filter them by area and shape (a blob that cannot be a marker is dropped
// from its coarse samples, before it is measured), split a marker from a
// darker region of its own hue by brightness (its centre from a circle fitted
// to its edge against the room where the region is flat), score each blob's shading and
// shape, and measure a sub-pixel centroid per marker.
#pragma once

#include <memory>
#include <mutex>
#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <vector>

#include "core/camera.h"
#include "core/protocol.h"
#include "core/result.h"
#include "pi-agent/color_lut.h"
#include "pi-agent/marker_config.h"

namespace station::agent {

struct SegmentOptions {
  // Label only every coarse_step-th pixel of every coarse_step-th row first,
  // then label fully only around what was found. 1 labels every pixel. A
  // blob narrower than coarse_step pixels may be missed (a 4 px disc is 13
  // px, below the default min_area). 4 reads a sixteenth of a frame that is
  // all marker colour: the first pass costs what the room's size does not.
  int coarse_step = 4;
  // A coarse component that fails the shape gate (not the area or length
  // limits) and is at most this large (px) is still labelled at full
  // resolution: coarse samples bridge gaps narrower than the step, so a
  // marker beside a patch of its hue can look joined to it there.
  double refine_area_px = 8000;
  // A blob's brightest pixel must exceed its marker's v_min by this many
  // levels (hysteresis): a surface whose brightness sits at the threshold
  // breaks up into speckle, whose fragments would be labelled and measured
  // only to fail the shape limits, and a marker that dim is lost to the
  // camera's noise anyway. The coarse pass drops a component whose samples
  // stay 4 levels lower still (a sample may miss the peak). 0 disables it.
  int peak_margin_v = 10;
  // Two plausible blobs of one colour make that marker ambiguous (nothing is
  // reported) unless the second is smaller than this fraction of the first.
  double ambiguity_ratio = 0.4;
  // Pixels around a blob used for the sub-pixel edge estimate (>= 2).
  int margin_px = 3;
  // The camera's intrinsics, where known (`pi-agent --intrinsics`). A
  // marker cut from a region of its hue is placed from part of its outline;
  // off the optical axis that outline is an ellipse, which a circle fitted
  // to half of it does not centre, so with the lens known the outline is
  // fitted as what it is, the cone of rays grazing a sphere (issue 14).
  std::optional<core::Intrinsics> lens;

  core::Status Validate() const;
};

// Why a blob was not reported.
enum class BlobVerdict {
  kAccepted,
  kTooSmall,
  kTooLarge,
  kNotRound,
  kElongated,
  kAmbiguous,
  kOutranked,
  kClipped,
  kLowQuality,  // round, but not shaded like a sphere (texture, mottled hue)
  kFaint,       // no pixel clearly inside the value range (SegmentOptions::peak_margin_v)
  kUnfitted     // cut from a region nearly as bright as its limb, and no outline to fit
};
const char* ToString(BlobVerdict verdict);

// One connected blob of one marker colour. Pixel coordinates follow OpenCV
// (origin at the centre of the top-left pixel).
struct Blob {
  int id = 0;                // marker id of the colour
  cv::Rect bbox;             // of the labelled pixels
  double pixel_count = 0;    // labelled pixels
  double area_px = 0;        // sub-pixel area (sum of edge coverage weights)
  double u = 0, v = 0;       // sub-pixel centroid (only for kAccepted, kAmbiguous, kOutranked)
  double circularity = 0;    // 1 - |blob xor moment ellipse| / pixel_count; 1 for a disc
  double aspect = 0;         // minor / major axis of the moment ellipse
  double edge_error_px = 0;  // largest distance of a boundary pixel from the moment ellipse's shape
  // How marker-like the blob is, 0..1 (shape, hue spread, smooth shading);
  // measured for blobs that pass the shape limits.
  double quality = 0;
  bool split = false;  // cut by brightness from a darker region of its hue
  BlobVerdict verdict = BlobVerdict::kAccepted;
};

struct Segmentation {
  // Accepted, by ascending id (then descending quality); at most
  // config.max_per_id per id, each with its quality.
  std::vector<core::MarkerObservation> markers;
  std::vector<Blob> blobs;  // every blob at least min_area/4, for previews and tests
};

// Segments one 8-bit BGR frame (CV_8UC3) with a fixed table. Pure; safe to
// call from many threads on one table.
Segmentation SegmentFrame(const cv::Mat& bgr, const ColorLut& lut,
                          const SegmentOptions& options = {});

// Holds the current table; the server's `config` message swaps it while the
// capture thread segments. Segment() and UpdateConfig() are thread-safe.
class Segmenter {
 public:
  // Precondition: options.Validate() ok (a CheckFailure names the bad field).
  explicit Segmenter(const MarkerConfig& config, SegmentOptions options = {});

  Segmentation Segment(const cv::Mat& bgr) const;
  // Builds a new table off the lock and swaps it in; a frame being segmented
  // keeps the table it started with.
  core::Status UpdateConfig(const MarkerConfig& config);
  MarkerConfig config() const;

 private:
  std::shared_ptr<const ColorLut> Current() const;

  SegmentOptions options_;
  mutable std::mutex mutex_;
  std::shared_ptr<const ColorLut> lut_;
};

// Draws blobs (white circle and cross: accepted; grey box and reason:
// refused; ids; all on a black outline, in no marker's colour) onto a copy
// of `bgr` for the preview.
cv::Mat DrawSegmentation(const cv::Mat& bgr, const Segmentation& segmentation,
                         const MarkerConfig& config);

}  // namespace station::agent
