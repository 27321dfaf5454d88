// The agent's preview message: decodable by core's decoder, its base64 a
// JPEG of the downscaled frame.
#include "pi-agent/preview.h"

#include <gtest/gtest.h>
#include <sodium.h>

#include <opencv2/imgcodecs.hpp>
#include <variant>
#include <vector>

#include "core/protocol.h"
#include "pi-agent/color_lut.h"
#include "pi-agent/synthetic_scene.h"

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

// The dashboard's colour tuner thresholds the preview: the drawn
// detections (accepted markers and refused decoys) must add no pixel to any
// marker's colour class, while the drawing is there to see.
TEST(DrawSegmentation, AnnotationsFallInNoMarkerClass) {
  core::Intrinsics in;
  in.width = 640;
  in.height = 480;
  in.K << 600, 0, 320, 0, 600, 240, 0, 0, 1;
  SceneOptions options;
  options.decoys = 12;
  options.seed = 3;
  const SceneRenderer renderer(
      core::Camera::FromModel("left", in, core::RigidTransform::Identity()), options);
  const ProbePath path(renderer.camera(), PathKind::kRandom, 380.0, 5, core::ThesisProbe());
  const auto pose = path.WorldFromTool(0.5);
  std::vector<MarkerTruth> truth;
  const cv::Mat bgr =
      renderer.Render(SceneRenderer::ToolSpheres(core::ThesisProbe(), pose), 1.0, 0, 0, &truth);
  const ColorLut lut(DefaultMarkerConfig());
  const Segmentation seg = SegmentFrame(bgr, lut);
  ASSERT_GE(seg.markers.size(), 3u);
  int refused = 0;
  for (const Blob& b : seg.blobs) refused += b.verdict != BlobVerdict::kAccepted ? 1 : 0;
  ASSERT_GT(refused, 0);

  const cv::Mat drawn = DrawSegmentation(bgr, seg, DefaultMarkerConfig());
  int changed = 0, newly_labelled = 0;
  for (int y = 0; y < bgr.rows; ++y) {
    for (int x = 0; x < bgr.cols; ++x) {
      const cv::Vec3b a = bgr.at<cv::Vec3b>(y, x), d = drawn.at<cv::Vec3b>(y, x);
      if (a == d) continue;
      ++changed;
      if (lut.Label(d[0], d[1], d[2]) != 0 &&
          lut.Label(d[0], d[1], d[2]) != lut.Label(a[0], a[1], a[2]))
        ++newly_labelled;
    }
  }
  EXPECT_GT(changed, 500);  // circles, crosses, boxes and labels
  EXPECT_EQ(newly_labelled, 0);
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
