// JPEG encoding and decoding of grayscale images with libjpeg-turbo.
#pragma once

#include <string>
#include <string_view>

#include "core/result.h"
#include "ct/image.h"

namespace station::ct {

// Baseline grayscale JPEG; quality in [1, 100]. Thread-safe.
core::Result<std::string> EncodeJpeg(const Image8& image, int quality);

// Decodes a JPEG to 8-bit grayscale (colour JPEGs are converted).
core::Result<Image8> DecodeJpeg(std::string_view jpeg);

}  // namespace station::ct
