// A BGR -> marker-label lookup table: classifies a pixel for all marker
// colours at once with one memory read, instead of an HSV conversion and one
// inRange pass per colour.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "pi-agent/marker_config.h"

namespace station::agent {

// 6 bits per channel (64^3 cells, 256 KiB): each cell is labelled by the HSV
// of its representative colour (4k + 2 per channel), so the table agrees
// exactly with cv::cvtColor + cv::inRange on representative colours and
// differs elsewhere only within 2 levels of a range boundary.
class ColorLut {
 public:
  static constexpr int kBits = 6;
  static constexpr int kShift = 8 - kBits;
  static constexpr int kCells = 1 << kBits;

  // Label 0 is background; label k (1-based) is config.markers[k-1].
  explicit ColorLut(const MarkerConfig& config);

  static int Index(uint8_t b, uint8_t g, uint8_t r) {
    return ((b >> kShift) << (2 * kBits)) | ((g >> kShift) << kBits) | (r >> kShift);
  }
  uint8_t Label(uint8_t b, uint8_t g, uint8_t r) const { return table_[Index(b, g, r)]; }
  const uint8_t* data() const { return table_.data(); }
  const MarkerConfig& config() const { return config_; }

 private:
  MarkerConfig config_;
  std::vector<uint8_t> table_;
};

// OpenCV's 8-bit BGR -> HSV (cv::COLOR_BGR2HSV: H = degrees / 2 in 0..179,
// S and V in 0..255), for one pixel, with OpenCV's rounding.
std::array<int, 3> BgrToHsv(uint8_t b, uint8_t g, uint8_t r);

}  // namespace station::agent
