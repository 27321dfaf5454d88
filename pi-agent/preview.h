// Low-rate JPEG previews with the detections drawn, for aiming cameras and
// tuning thresholds from the dashboard (a protocol extension, see
// docs/pi-agent.md).
#pragma once

#include <cstdint>
#include <opencv2/core.hpp>
#include <string>

#include "pi-agent/segmenter.h"

namespace station::agent {

struct PreviewOptions {
  int max_width = 480;  // downscaled to at most this width
  int jpeg_quality = 70;
  // Stay well under the server's 64 KiB message limit: quality is lowered
  // until the encoded message fits.
  size_t max_message_bytes = 60 * 1024;
};

// The `preview` message (core::PreviewMessage, encoded by core::Encode) of
// the frame with its detections drawn; empty if even the lowest quality does
// not fit.
std::string EncodePreviewMessage(const std::string& camera, int64_t seq, const cv::Mat& bgr,
                                 const Segmentation& segmentation, const MarkerConfig& config,
                                 const PreviewOptions& options = {});

}  // namespace station::agent
