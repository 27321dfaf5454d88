// Tests of the TurboJPEG wrappers.
#include "ct/jpeg.h"

#include <gtest/gtest.h>

#include <cstdlib>

namespace station::ct {
namespace {

TEST(EncodeJpeg, RoundTripsAGrayscaleImage) {
  Image8 image(64, 48);
  for (int v = 0; v < 48; ++v) {
    for (int u = 0; u < 64; ++u) image.at(u, v) = static_cast<std::uint8_t>(u * 3 + v);
  }
  auto jpeg = EncodeJpeg(image, 95);
  ASSERT_TRUE(jpeg.ok()) << jpeg.error().message;
  EXPECT_EQ(static_cast<unsigned char>((*jpeg)[0]), 0xFF);
  EXPECT_EQ(static_cast<unsigned char>((*jpeg)[1]), 0xD8);
  auto decoded = DecodeJpeg(*jpeg);
  ASSERT_TRUE(decoded.ok()) << decoded.error().message;
  ASSERT_EQ(decoded->width, 64);
  ASSERT_EQ(decoded->height, 48);
  int worst = 0;
  for (std::size_t n = 0; n < image.pixels.size(); ++n) {
    worst = std::max(worst, std::abs(int{image.pixels[n]} - int{decoded->pixels[n]}));
  }
  EXPECT_LE(worst, 6);
}

TEST(EncodeJpeg, RejectsBadInput) {
  EXPECT_FALSE(EncodeJpeg(Image8(), 90).ok());
  EXPECT_FALSE(EncodeJpeg(Image8(8, 8), 0).ok());
  EXPECT_FALSE(EncodeJpeg(Image8(8, 8), 101).ok());
  EXPECT_FALSE(DecodeJpeg("not a jpeg").ok());
}

}  // namespace
}  // namespace station::ct
