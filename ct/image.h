// Grayscale images for DRRs (8-bit for display, float for line integrals),
// with PGM reading and writing for golden-image tests.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "core/result.h"

namespace station::ct {

// Row-major, pixel (u, v) at index v * width + u; OpenCV pixel convention.
template <typename T>
struct Image {
  int width = 0;
  int height = 0;
  std::vector<T> pixels;

  Image() = default;
  Image(int w, int h, T fill = T{})
      : width(w),
        height(h),
        pixels(static_cast<std::size_t>(w) * static_cast<std::size_t>(h), fill) {}
  T& at(int u, int v) { return pixels[static_cast<std::size_t>(v) * width + u]; }
  const T& at(int u, int v) const { return pixels[static_cast<std::size_t>(v) * width + u]; }
};
using Image8 = Image<std::uint8_t>;
using ImageF = Image<float>;

// Binary PGM (P5, maxval 255).
std::string EncodePgm(const Image8& image);
core::Result<Image8> ReadPgm(const std::filesystem::path& path);

}  // namespace station::ct
