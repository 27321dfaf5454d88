// Segmentation speed and centroid error: the thesis' four-pass method
// (Appendix B) against the one-pass lookup-table segmenter, on the same
// rendered 1920x1080 and 960x540 frames, one thread.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "bench/thesis_segmentation.h"
#include "core/io/clock.h"
#include "pi-agent/segmenter.h"
#include "pi-agent/synthetic_scene.h"

namespace {

using station::agent::ColorLut;
using station::agent::MarkerConfig;
using station::agent::MarkerTruth;

using station::bench::Centroid;
using station::bench::ThesisFourPass;

std::vector<Centroid> OnePass(const cv::Mat& image, const ColorLut& lut,
                              const station::agent::SegmentOptions& o) {
  std::vector<Centroid> out;
  for (const auto& m : station::agent::SegmentFrame(image, lut, o).markers)
    out.push_back({m.id, m.u, m.v});
  return out;
}

struct Scene {
  std::vector<cv::Mat> frames;
  std::vector<std::vector<MarkerTruth>> truth;
};

Scene Render(int width, int height, int n) {
  // The thesis rig: cameras about 600 mm from the probe; a 1920x1080 camera
  // with a 60 degree horizontal field (f = 1663 px), 960x540 the same lens
  // binned.
  station::core::Intrinsics in;
  in.width = width;
  in.height = height;
  const double f = 1663.0 * width / 1920.0;
  in.K << f, 0, (width - 1) / 2.0, 0, f, (height - 1) / 2.0, 0, 0, 1;
  in.distortion = {-0.1, 0.03, 0, 0, 0};
  const auto camera =
      station::core::Camera::FromModel("left", in, station::core::RigidTransform::Identity());
  station::agent::SceneOptions options;
  options.seed = 3;
  const station::agent::SceneRenderer renderer(camera, options);
  const station::agent::ProbePath path(camera, station::agent::PathKind::kRandom, 600, 5,
                                       station::core::ThesisProbe());
  Scene s;
  for (int i = 0; i < n; ++i) {
    const auto pose = path.WorldFromTool(i * 0.45);
    std::vector<MarkerTruth> truth;
    s.frames.push_back(renderer.Render(
        station::agent::SceneRenderer::ToolSpheres(station::core::ThesisProbe(), pose),
        0.9 + 0.1 * std::sin(i), i * 7, i * 3, &truth, &pose));
    s.truth.push_back(truth);
  }
  return s;
}

struct Result {
  double ms = 0;
  double rms_px = 0;
  int found = 0, expected = 0;
};

template <typename F>
Result Measure(const Scene& scene, int repeats, F&& method) {
  Result r;
  double sum_sq = 0;
  for (size_t i = 0; i < scene.frames.size(); ++i) {
    const auto found = method(scene.frames[i]);
    for (const auto& t : scene.truth[i]) {
      if (!t.in_image || t.visible_fraction < 0.999) continue;
      ++r.expected;
      for (const auto& c : found) {
        if (c.id != t.id) continue;
        sum_sq += (c.u - t.u) * (c.u - t.u) + (c.v - t.v) * (c.v - t.v);
        ++r.found;
      }
    }
  }
  r.rms_px = r.found > 0 ? std::sqrt(sum_sq / r.found) : 0;
  // The fastest of `repeats` passes over all frames: the machine this runs
  // on may be shared, and interference only ever adds time.
  r.ms = 1e300;
  for (int k = 0; k < repeats; ++k) {
    const auto t0 = std::chrono::steady_clock::now();
    for (const auto& frame : scene.frames) {
      const auto c = method(frame);
      if (c.size() > 100) std::printf("?");  // keeps the call from being optimised away
    }
    r.ms = std::min(r.ms, station::core::MsSince(t0) / static_cast<double>(scene.frames.size()));
  }
  return r;
}

}  // namespace

int main() {
  cv::setNumThreads(1);
  const MarkerConfig config = station::agent::DefaultMarkerConfig();
  const ColorLut lut(config);
  station::agent::SegmentOptions coarse, full;
  full.coarse_step = 1;
  std::printf(
      "segmentation_bench: one thread (cv::setNumThreads(1)), best of N passes over 12 frames, "
      "%s\n",
      cv::getBuildInformation().find("AVX2") != std::string::npos ? "OpenCV with AVX2 dispatch"
                                                                  : "OpenCV");
  std::printf("%-10s %-28s %10s %9s %9s %10s %9s\n", "frame", "method", "ms/frame", "ns/pixel",
              "speedup", "rms px", "found");
  for (const auto& [w, h] : std::vector<std::pair<int, int>>{{1920, 1080}, {960, 540}}) {
    const Scene scene = Render(w, h, 12);
    const int repeats = w > 1000 ? 8 : 20;
    const Result base =
        Measure(scene, repeats, [&](const cv::Mat& f) { return ThesisFourPass(f, config); });
    const Result one_full =
        Measure(scene, repeats * 4, [&](const cv::Mat& f) { return OnePass(f, lut, full); });
    const Result one =
        Measure(scene, repeats * 4, [&](const cv::Mat& f) { return OnePass(f, lut, coarse); });
    const double pixels = static_cast<double>(w) * h;
    const std::string res = std::to_string(w) + "x" + std::to_string(h);
    const auto row = [&](const char* name, const Result& r) {
      std::printf("%-10s %-28s %10.3f %9.3f %8.1fx %10.3f %5d/%d\n", res.c_str(), name, r.ms,
                  r.ms * 1e6 / pixels, base.ms / r.ms, r.rms_px, r.found, r.expected);
    };
    row("thesis four-pass (App. B)", base);
    row("one-pass LUT, every pixel", one_full);
    row("one-pass LUT, coarse step 4", one);
  }
  return 0;
}
