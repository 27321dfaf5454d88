// The agent's preview message: decodable by core's decoder, its base64 a
// JPEG of the downscaled frame.
#include "pi-agent/preview.h"

#include <gtest/gtest.h>
#include <sodium.h>

#include <opencv2/imgcodecs.hpp>
#include <variant>
#include <vector>

#include "core/protocol.h"

namespace station::agent {
namespace {

TEST(EncodePreviewMessage, DecodesToAJpegOfTheDownscaledFrame) {
  const cv::Mat bgr(540, 960, CV_8UC3, cv::Scalar(40, 90, 160));
  const std::string text =
      EncodePreviewMessage("left", 7, bgr, Segmentation{}, DefaultMarkerConfig());
  ASSERT_FALSE(text.empty());
  auto parsed = core::ParseAgentMessage(text);
  ASSERT_TRUE(parsed.ok()) << parsed.error().message;
  const auto& preview = std::get<core::PreviewMessage>(*parsed);
  EXPECT_EQ(preview.camera, "left");
  EXPECT_EQ(preview.seq, 7);
  EXPECT_EQ(preview.width, 480);
  EXPECT_EQ(preview.height, 270);

  std::vector<uint8_t> jpeg(preview.jpeg_base64.size());
  size_t jpeg_size = 0;
  ASSERT_EQ(sodium_base642bin(jpeg.data(), jpeg.size(), preview.jpeg_base64.data(),
                              preview.jpeg_base64.size(), nullptr, &jpeg_size, nullptr,
                              sodium_base64_VARIANT_ORIGINAL),
            0);
  jpeg.resize(jpeg_size);
  const cv::Mat decoded = cv::imdecode(jpeg, cv::IMREAD_COLOR);
  EXPECT_EQ(decoded.cols, 480);
  EXPECT_EQ(decoded.rows, 270);
}

TEST(EncodePreviewMessage, EmptyWhenEvenTheLowestQualityDoesNotFit) {
  const cv::Mat bgr(540, 960, CV_8UC3, cv::Scalar(40, 90, 160));
  PreviewOptions options;
  options.max_message_bytes = 64;
  EXPECT_TRUE(
      EncodePreviewMessage("left", 7, bgr, Segmentation{}, DefaultMarkerConfig(), options).empty());
}

}  // namespace
}  // namespace station::agent
