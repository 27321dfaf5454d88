// C-arm preview benchmark: what one frame of a trainee's drag costs the
// server. A drag asks GET /api/views/render.jpg for a new angle each frame
// (256^2 while moving, the full 512^2 on release), so every frame is a cache
// miss: DRR + JPEG through CtViewProvider::RenderSizedJpeg, as render.jpg
// runs it. Medians and 95th percentiles over a sweep of distinct angles.
#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <string>
#include <thread>
#include <vector>

#include "core/io/clock.h"
#include "ct/volume_io.h"
#include "server/views/ct_view_provider.h"

namespace {

using station::server::RenderRequest;
using station::server::views::CtViewOptions;
using station::server::views::CtViewProvider;

struct Timing {
  double median_ms = 0;
  double p95_ms = 0;
  size_t bytes = 0;  // JPEG size of the last frame
};

// `frames` renders of `side`^2 at angles 0.5 degrees apart (a drag), each new
// to the cache; false when one fails.
bool TimeSweep(const CtViewProvider& provider, int side, int frames, double orbital0, Timing* out) {
  std::vector<double> ms;
  for (int n = 0; n < frames; ++n) {
    const RenderRequest request{orbital0 + 0.5 * n, 10.0 - 0.25 * n, side, side};
    const auto start = std::chrono::steady_clock::now();
    auto jpeg = provider.RenderSizedJpeg(request);
    ms.push_back(station::core::MsSince(start));
    if (!jpeg.ok()) {
      std::fprintf(stderr, "carm_preview_bench: %s\n", jpeg.error().message.c_str());
      return false;
    }
    out->bytes = jpeg->size();
  }
  std::sort(ms.begin(), ms.end());
  out->median_ms = ms[ms.size() / 2];
  out->p95_ms = ms[std::min(ms.size() - 1, ms.size() * 95 / 100)];
  return true;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"carm_preview_bench: render.jpg cost per C-arm preview frame"};
  std::string ct = "data/ct/totalseg-example-ct/example_ct.nii.gz";
  int frames = 40;
  int threads = 2;
  app.add_option("--ct", ct, "CT volume (pelvis by default)")->capture_default_str();
  app.add_option("--frames", frames, "frames per size (distinct angles)")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--threads", threads, "render threads")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  CLI11_PARSE(app, argc, argv);

  auto volume = station::ct::LoadVolume(ct);
  if (!volume.ok()) {
    std::fprintf(stderr, "carm_preview_bench: %s\n", volume.error().message.c_str());
    return 1;
  }
  const auto dims = volume->dims();
  CtViewOptions options;
  options.drr.threads = threads;
  options.render_cache_entries = 1;
  auto provider =
      CtViewProvider::Create(std::move(volume).value(), station::core::RigidTransform{}, options);
  if (!provider.ok()) {
    std::fprintf(stderr, "carm_preview_bench: %s\n", provider.error().message.c_str());
    return 1;
  }
  // Warm-up: the first render builds the renderer's mu volume.
  (void)(*provider)->RenderSizedJpeg({0, 0, 64, 64});
  std::printf("CT %s (%dx%dx%d), hardware threads %u, render threads %d, %d frames per size\n",
              ct.c_str(), dims.x(), dims.y(), dims.z(), std::thread::hardware_concurrency(),
              threads, frames);
  std::printf("%-34s %10s %10s %10s\n", "render.jpg frame (DRR + JPEG)", "median ms", "p95 ms",
              "bytes");
  double orbital0 = -30;
  for (const int side : {256, 512}) {
    Timing t;
    if (!TimeSweep(**provider, side, frames, orbital0, &t)) return 1;
    orbital0 += 1.0;  // other angles than the last size's: no cache hit
    std::printf("%-34s %10.2f %10.2f %10zu\n",
                (std::to_string(side) + "x" + std::to_string(side) +
                 (side == 256 ? " (preview)" : " (on release)"))
                    .c_str(),
                t.median_ms, t.p95_ms, t.bytes);
  }
  return 0;
}
