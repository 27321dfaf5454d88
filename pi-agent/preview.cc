// Preview rendering, JPEG encoding and base64 (libsodium).
#include "pi-agent/preview.h"

#include <sodium.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "core/protocol.h"

namespace station::agent {
namespace {

// RFC 4648 base64 with padding, as PreviewMessage::jpeg_base64 holds it.
std::string Base64(const std::vector<uint8_t>& bytes) {
  // The encoded length includes the terminating NUL.
  std::string out(sodium_base64_ENCODED_LEN(bytes.size(), sodium_base64_VARIANT_ORIGINAL), '\0');
  sodium_bin2base64(out.data(), out.size(), bytes.data(), bytes.size(),
                    sodium_base64_VARIANT_ORIGINAL);
  out.pop_back();
  return out;
}

}  // namespace

std::string EncodePreviewMessage(const std::string& camera, int64_t seq, const cv::Mat& bgr,
                                 const Segmentation& segmentation, const MarkerConfig& config,
                                 const PreviewOptions& options) {
  // Draw at full resolution (thin lines survive the downscale as AA), then shrink.
  cv::Mat drawn = DrawSegmentation(bgr, segmentation, config);
  if (drawn.cols > options.max_width) {
    const double s = static_cast<double>(options.max_width) / drawn.cols;
    cv::resize(drawn, drawn, cv::Size(), s, s, cv::INTER_AREA);
  }
  for (int quality = options.jpeg_quality; quality >= 20; quality -= 15) {
    std::vector<uint8_t> jpeg;
    cv::imencode(".jpg", drawn, jpeg, {cv::IMWRITE_JPEG_QUALITY, quality});
    std::string text =
        core::Encode(core::PreviewMessage{camera, seq, drawn.cols, drawn.rows, Base64(jpeg)});
    if (text.size() <= options.max_message_bytes) return text;
  }
  return {};
}

}  // namespace station::agent
