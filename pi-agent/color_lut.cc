// Builds the BGR -> label table from the HSV ranges of a marker config.
#include "pi-agent/color_lut.h"

#include <opencv2/imgproc.hpp>

namespace station::agent {

std::array<int, 3> BgrToHsv(uint8_t b, uint8_t g, uint8_t r) {
  // Let OpenCV convert so the table matches cv::cvtColor bit for bit.
  cv::Mat bgr(1, 1, CV_8UC3, cv::Scalar(b, g, r)), hsv;
  cv::cvtColor(bgr, hsv, cv::COLOR_BGR2HSV);
  const cv::Vec3b p = hsv.at<cv::Vec3b>(0, 0);
  return {p[0], p[1], p[2]};
}

ColorLut::ColorLut(const MarkerConfig& config)
    : config_(config), table_(size_t{1} << (3 * kBits), 0) {
  // Convert all representative colours in one cvtColor call (64^3 pixels).
  cv::Mat bgr(kCells * kCells, kCells, CV_8UC3);
  for (int b = 0; b < kCells; ++b) {
    for (int g = 0; g < kCells; ++g) {
      auto* row = bgr.ptr<cv::Vec3b>(b * kCells + g);
      for (int r = 0; r < kCells; ++r) {
        row[r] = cv::Vec3b(static_cast<uint8_t>((b << kShift) + 2),
                           static_cast<uint8_t>((g << kShift) + 2),
                           static_cast<uint8_t>((r << kShift) + 2));
      }
    }
  }
  cv::Mat hsv;
  cv::cvtColor(bgr, hsv, cv::COLOR_BGR2HSV);
  for (int b = 0; b < kCells; ++b) {
    for (int g = 0; g < kCells; ++g) {
      const auto* row = hsv.ptr<cv::Vec3b>(b * kCells + g);
      for (int r = 0; r < kCells; ++r) {
        const cv::Vec3b p = row[r];
        uint8_t label = 0;
        for (size_t k = 0; k < config_.markers.size(); ++k) {
          if (config_.markers[k].Contains(p[0], p[1], p[2])) {
            label = static_cast<uint8_t>(k + 1);
            break;
          }
        }
        table_[static_cast<size_t>((b << (2 * kBits)) | (g << kBits) | r)] = label;
      }
    }
  }
}

}  // namespace station::agent
