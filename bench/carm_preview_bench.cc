// C-arm preview benchmark: what one frame of a trainee's drag costs the
// server. A drag asks GET /api/views/render.jpg for a new angle each frame
// (256^2 while moving, the full 512^2 on release), so every frame is a cache
// miss: DRR + JPEG through CtViewProvider::RenderSizedJpeg, as render.jpg
// runs it. Medians and 95th percentiles over a sweep of distinct angles,
// and the median CPU time a frame (all threads; what a loaded machine does
// not inflate). The preview rows show the served path beside the previous
// ones (full-resolution CT; and the DRR's own ray pitch). With --threads 1
// the frame renders on the calling thread, so its wall time less the time
// it waited for a CPU (/proc/thread-self/schedstat) is what the frame takes
// on an otherwise idle machine ("unloaded" columns): the figure a shared,
// loaded build machine cannot give directly.
#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <fstream>
#include <string>
#include <thread>
#include <tuple>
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
  double cpu_ms = 0;  // median CPU time of the process (all threads) a frame
  size_t bytes = 0;   // JPEG size of the last frame
  // Wall time less the run-queue wait (one render thread only), ms.
  double unloaded_median_ms = 0, unloaded_p95_ms = 0;
};

// Time this thread has spent runnable but waiting for a CPU, ms (the second
// field of schedstat, ns); 0 where the kernel does not report it.
double RunQueueWaitMs() {
  std::ifstream in("/proc/thread-self/schedstat");
  double on_cpu_ns = 0, waiting_ns = 0;
  in >> on_cpu_ns >> waiting_ns;
  return in ? waiting_ns * 1e-6 : 0.0;
}

// The median and 95th percentile of `ms` (sorted in place).
std::pair<double, double> MedianP95(std::vector<double>& ms) {
  std::sort(ms.begin(), ms.end());
  return {ms[ms.size() / 2], ms[std::min(ms.size() - 1, ms.size() * 95 / 100)]};
}

double CpuMs() {
  timespec t{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) * 1e3 + static_cast<double>(t.tv_nsec) * 1e-6;
}

// `frames` renders of `side`^2 at angles 0.5 degrees apart (a drag), each new
// to the cache; false when one fails.
bool TimeSweep(const CtViewProvider& provider, int side, int frames, double orbital0, Timing* out) {
  std::vector<double> ms, cpu, unloaded;
  for (int n = 0; n < frames; ++n) {
    const RenderRequest request{orbital0 + 0.5 * n, 10.0 - 0.25 * n, side, side};
    const auto start = std::chrono::steady_clock::now();
    const double cpu0 = CpuMs(), wait0 = RunQueueWaitMs();
    auto jpeg = provider.RenderSizedJpeg(request);
    cpu.push_back(CpuMs() - cpu0);
    ms.push_back(station::core::MsSince(start));
    unloaded.push_back(ms.back() - (RunQueueWaitMs() - wait0));
    if (!jpeg.ok()) {
      std::fprintf(stderr, "carm_preview_bench: %s\n", jpeg.error().message.c_str());
      return false;
    }
    out->bytes = jpeg->size();
  }
  std::tie(out->median_ms, out->p95_ms) = MedianP95(ms);
  std::tie(out->unloaded_median_ms, out->unloaded_p95_ms) = MedianP95(unloaded);
  std::sort(cpu.begin(), cpu.end());
  out->cpu_ms = cpu[cpu.size() / 2];
  return true;
}

// One row of the table: a frame size and how previews are rendered.
struct Case {
  std::string what;
  int side;
  int preview_pitch;  // CtViewOptions::preview_ray_pitch_px; 1: the DRR's own pitch
  bool downsample;    // CtViewOptions::preview_downsample
};

const std::vector<Case>& Cases() {
  static const std::vector<Case> cases = {
      {"256x256 (preview as served)", 256, 2, true},
      {"256x256 (preview, ray pitch >= 3)", 256, 3, true},
      {"256x256 (preview, full-resolution CT)", 256, 2, false},
      {"256x256 (preview, the DRR's own pitch, full CT)", 256, 1, false},
      {"512x512 (on release)", 512, 2, true},
  };
  return cases;
}

// One CT: each Case's frames, on a provider of its own.
bool TimeCt(const std::string& name, const std::string& path, int frames, int threads) {
  auto volume = station::ct::LoadVolume(path);
  if (!volume.ok()) {
    std::fprintf(stderr, "carm_preview_bench: %s\n", volume.error().message.c_str());
    return false;
  }
  const auto dims = volume->dims();
  std::printf("\n%s CT %s (%dx%dx%d)\n", name.c_str(), path.c_str(), dims.x(), dims.y(), dims.z());
  std::printf("%-50s %9s %9s %9s %7s", "render.jpg frame (DRR + JPEG, cache miss)", "median ms",
              "p95 ms", "CPU ms", "bytes");
  if (threads == 1) std::printf(" %10s %10s", "unloaded", "unl. p95");
  std::printf("\n");
  double orbital0 = -30;
  for (const Case& c : Cases()) {
    CtViewOptions options;
    options.drr.threads = threads;
    options.render_cache_entries = 1;
    options.preview_ray_pitch_px = c.preview_pitch;
    options.preview_downsample = c.downsample;
    auto provider = CtViewProvider::Create(*volume, station::core::RigidTransform{}, options);
    if (!provider.ok()) {
      std::fprintf(stderr, "carm_preview_bench: %s\n", provider.error().message.c_str());
      return false;
    }
    (void)(*provider)->RenderSizedJpeg({0, 0, 64, 64});  // warm-up: builds the mu volume
    Timing t;
    if (!TimeSweep(**provider, c.side, frames, orbital0, &t)) return false;
    orbital0 += 1.0;  // other angles than the last sweep's: no cache hit
    std::printf("%-50s %9.2f %9.2f %9.2f %7zu", c.what.c_str(), t.median_ms, t.p95_ms, t.cpu_ms,
                t.bytes);
    if (threads == 1) std::printf(" %10.2f %10.2f", t.unloaded_median_ms, t.unloaded_p95_ms);
    std::printf("\n");
  }
  return true;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"carm_preview_bench: render.jpg cost per C-arm preview frame"};
  std::string pelvis = "data/ct/totalseg-example-ct/example_ct.nii.gz";
  std::string head = "/usr/share/doc/invesalius-examples/examples/Cranium.inv3";
  int frames = 40;
  int threads = 2;
  app.add_option("--pelvis", pelvis, "pelvis CT (the station's default; \"\" for none)")
      ->capture_default_str();
  app.add_option("--head", head, "head CT (\"\" for none)")->capture_default_str();
  app.add_option("--frames", frames, "frames per case (distinct angles)")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--threads", threads, "render threads")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  CLI11_PARSE(app, argc, argv);

  double load[3] = {0, 0, 0};
  if (getloadavg(load, 3) != 3) load[0] = load[1] = load[2] = -1;
  std::printf("hardware threads %u, render threads %d, %d frames per case, load %.2f %.2f %.2f\n",
              std::thread::hardware_concurrency(), threads, frames, load[0], load[1], load[2]);
  if (!pelvis.empty() && !TimeCt("pelvis", pelvis, frames, threads)) return 1;
  if (!head.empty() && !TimeCt("head", head, frames, threads)) return 1;
  return 0;
}
