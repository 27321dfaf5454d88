// Preview rendering, JPEG encoding and base64.
#include "pi-agent/preview.h"

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <vector>

namespace station::agent {

std::string Base64Encode(std::string_view bytes) {
  static constexpr char kAlphabet[] =
      "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((bytes.size() + 2) / 3 * 4);
  size_t i = 0;
  for (; i + 2 < bytes.size(); i += 3) {
    const uint32_t v = (static_cast<uint32_t>(static_cast<uint8_t>(bytes[i])) << 16) |
                       (static_cast<uint32_t>(static_cast<uint8_t>(bytes[i + 1])) << 8) |
                       static_cast<uint8_t>(bytes[i + 2]);
    out += kAlphabet[(v >> 18) & 63];
    out += kAlphabet[(v >> 12) & 63];
    out += kAlphabet[(v >> 6) & 63];
    out += kAlphabet[v & 63];
  }
  if (i + 1 == bytes.size()) {
    const uint32_t v = static_cast<uint32_t>(static_cast<uint8_t>(bytes[i])) << 16;
    out += kAlphabet[(v >> 18) & 63];
    out += kAlphabet[(v >> 12) & 63];
    out += "==";
  } else if (i + 2 == bytes.size()) {
    const uint32_t v = (static_cast<uint32_t>(static_cast<uint8_t>(bytes[i])) << 16) |
                       (static_cast<uint32_t>(static_cast<uint8_t>(bytes[i + 1])) << 8);
    out += kAlphabet[(v >> 18) & 63];
    out += kAlphabet[(v >> 12) & 63];
    out += kAlphabet[(v >> 6) & 63];
    out += '=';
  }
  return out;
}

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
    nlohmann::json j{
        {"type", "preview"},
        {"camera", camera},
        {"seq", seq},
        {"width", drawn.cols},
        {"height", drawn.rows},
        {"jpeg_base64",
         Base64Encode(std::string_view(reinterpret_cast<const char*>(jpeg.data()), jpeg.size()))}};
    std::string text = j.dump();
    if (text.size() <= options.max_message_bytes) return text;
  }
  return {};
}

}  // namespace station::agent
