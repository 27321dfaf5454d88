// DRR benchmark: 512^2 and 256^2 renders of the head and pelvis CTs, a shot
// with a steel tool composited in, JPEG encoding, and `plastimatch drr` (exact ray tracing) on the
// same volume and geometry, timed in the same run. Medians of N runs; prints a table.
#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>
#include <thread>
#include <vector>

#include "core/io/clock.h"
#include "ct/carm_geometry.h"
#include "ct/cpu_drr_renderer.h"
#include "ct/jpeg.h"
#include "ct/metal_composite.h"
#include "ct/volume_io.h"

namespace {

namespace fs = std::filesystem;
using namespace station::ct;

double MedianMs(int runs, const std::function<void()>& work) {
  std::vector<double> ms;
  for (int n = 0; n < runs; ++n) {
    const auto start = std::chrono::steady_clock::now();
    work();
    ms.push_back(station::core::MsSince(start));
  }
  std::sort(ms.begin(), ms.end());
  return ms[ms.size() / 2];
}

// plastimatch ignores direction cosines, so hand it the volume with its axes
// flipped to the identity direction (same voxels, same patient positions).
Volume WithIdentityDirection(const Volume& v) {
  const Eigen::Matrix3d& r = v.direction();
  Eigen::Vector3i sign;
  for (int a = 0; a < 3; ++a) sign[a] = r(a, a) < 0 ? -1 : 1;
  if (!(r.cwiseAbs() - Eigen::Matrix3d::Identity()).isZero(1e-6)) return v;  // oblique: as is
  const Eigen::Vector3i& d = v.dims();
  std::vector<float> hu(v.hu().size());
  for (int k = 0; k < d.z(); ++k) {
    for (int j = 0; j < d.y(); ++j) {
      for (int i = 0; i < d.x(); ++i) {
        const int si = sign.x() > 0 ? i : d.x() - 1 - i;
        const int sj = sign.y() > 0 ? j : d.y() - 1 - j;
        const int sk = sign.z() > 0 ? k : d.z() - 1 - k;
        hu[(static_cast<std::size_t>(k) * d.y() + j) * d.x() + i] = v.At(si, sj, sk);
      }
    }
  }
  Eigen::Vector3d origin = v.origin_mm();
  for (int a = 0; a < 3; ++a) {
    if (sign[a] < 0) origin[a] -= (d[a] - 1) * v.spacing_mm()[a];
  }
  return Volume(d, v.spacing_mm(), Eigen::Matrix3d::Identity(), origin, std::move(hu), v.source());
}

// Largest value of a plastimatch PFM (a check that its rays hit the volume).
double PfmMax(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::string magic;
  int w = 0, h = 0;
  double scale = 0;
  in >> magic >> w >> h >> scale;
  in.get();
  std::vector<float> values(static_cast<std::size_t>(std::max(0, w * h)));
  in.read(reinterpret_cast<char*>(values.data()), static_cast<std::streamsize>(values.size() * 4));
  if (magic != "Pf" || !in) return -1;
  return *std::max_element(values.begin(), values.end());
}

struct Row {
  std::string what;
  double ms;
  std::string note;
};

// Ratios of a plastimatch time to ours (auto ray pitch, one ray per pixel).
std::string Ratios(double theirs, double auto512, double exact512) {
  return "ratio vs ours auto: " + std::to_string(theirs / auto512).substr(0, 5) +
         "x, vs one ray per pixel: " + std::to_string(theirs / exact512).substr(0, 5) + "x";
}

struct Ours {
  View view512;
  DrrOptions exact;  // one ray per pixel
  double auto512 = 0, exact512 = 0;
};

// Our 512^2 and 256^2 renders of `volume`, auto ray pitch and one ray per
// pixel; the last auto 512^2 image goes to *jpeg_input.
Ours TimeOurs(const CpuDrrRenderer& renderer, const std::string& name, const Volume& volume,
              int threads, int runs, std::vector<Row>& rows, Image8* jpeg_input) {
  const std::string dims = std::to_string(volume.dims().x()) + "x" +
                           std::to_string(volume.dims().y()) + "x" +
                           std::to_string(volume.dims().z());
  const ViewSpec ap{"ap", "AP", 0, 0};
  Ours ours{MakeView(CarmGeometry{}, ap, volume, 512, 512), {}, 0, 0};
  const View view256 = MakeView(CarmGeometry{}, ap, volume, 256, 256);
  DrrOptions options;
  options.threads = threads;
  renderer.Render(volume, ours.view512, options);  // warm-up: builds the mu volume
  const int pitch512 = RayPitchPx(volume, ours.view512, options);
  const int pitch256 = RayPitchPx(volume, view256, options);
  ours.auto512 =
      MedianMs(runs, [&] { *jpeg_input = renderer.Render(volume, ours.view512, options); });
  const double auto256 = MedianMs(runs, [&] { renderer.Render(volume, view256, options); });
  ours.exact = options;
  ours.exact.ray_pitch_px = 1;
  ours.exact512 = MedianMs(runs, [&] { renderer.Render(volume, ours.view512, ours.exact); });
  const double exact256 = MedianMs(runs, [&] { renderer.Render(volume, view256, ours.exact); });
  rows.push_back({name + " 512x512 DRR (auto ray pitch " + std::to_string(pitch512) + ")",
                  ours.auto512, dims});
  rows.push_back({name + " 512x512 DRR (one ray per pixel)", ours.exact512, dims});
  rows.push_back(
      {name + " 256x256 DRR (auto ray pitch " + std::to_string(pitch256) + ")", auto256, dims});
  rows.push_back({name + " 256x256 DRR (one ray per pixel)", exact256, dims});
  return ours;
}

// A shot with one steel tool (3 mm x 150 mm, oblique through the
// isocentre, about 370 px long on a 512^2 image) composited into the view's
// kept line integrals: the chords alone, and the whole shot image (copy of
// the integrals, chords, display transform with the CT's window).
void TimeComposite(const CpuDrrRenderer& renderer, const std::string& name, const Volume& volume,
                   int threads, int runs, std::vector<Row>& rows) {
  DrrOptions options;
  options.threads = threads;
  const View view = MakeView(CarmGeometry{}, {"ap", "AP", 0, 0}, volume, 512, 512);
  const ViewIntegrals kept = KeepIntegrals(
      view, renderer.LineIntegralsAtPitch(volume, view, options, RayPitchPx(volume, view, options)),
      options);
  const Eigen::Vector3d axis = Eigen::Vector3d(0.7, 0.2, 0.68).normalized();
  const MetalCylinder tool{view.isocentre_mm - 75.0 * axis, axis, 150.0, 3.0,
                           *MaterialMuPerMm("steel")};
  for (const int n : {1, 2}) {
    const CompositeOptions composite{.samples_per_side = n};
    ImageF l = kept.line_integrals;
    int changed = 0;
    const double chords = MedianMs(runs, [&] {
      l = kept.line_integrals;  // untimed share is small: a 1 MB copy
      changed = AddCylinder(view, tool, composite, l);
    });
    const std::string sub = std::to_string(n) + "x" + std::to_string(n);
    rows.push_back({name + " 512x512 one tool: copy + AddCylinder (edge rays " + sub + ")", chords,
                    std::to_string(changed) + " px changed"});
    const double shot =
        MedianMs(runs, [&] { (void)CompositeFluoroscopy(kept, {tool}, composite, options); });
    rows.push_back(
        {name + " 512x512 one tool: whole shot image (edge rays " + sub + ")", shot, "no JPEG"});
    DrrOptions noisy = options;
    noisy.noise_photons = 2e4;
    const double all =
        MedianMs(runs, [&] { (void)CompositeFluoroscopy(kept, {tool}, composite, noisy); });
    rows.push_back({name + " 512x512 one tool: shot with quantum noise (edge rays " + sub + ")",
                    all, "every pixel mapped"});
  }
}

// `plastimatch drr` on the same volume and geometry; false (after saying
// why) when it cannot run.
bool TimePlastimatch(const CpuDrrRenderer& renderer, const std::string& name, const Volume& volume,
                     const Ours& ours, const fs::path& tmp, int runs, std::vector<Row>& rows) {
  const fs::path mha = tmp / (name + ".mha");
  if (auto s = WriteMetaImage(WithIdentityDirection(volume), mha); !s.ok()) {
    std::fprintf(stderr, "drr_bench: %s\n", s.error().message.c_str());
    return false;
  }
  // Same geometry: source 700 mm posterior of the isocentre, detector
  // 1020 mm from the source, 300 mm square, 512^2 pixels, AP.
  const View& view512 = ours.view512;
  const Eigen::Vector3d iso = view512.isocentre_mm;
  char command[2048];
  std::snprintf(command, sizeof(command),
                "plastimatch drr -A cpu -i exact -t pfm --sad %g --sid %g -r \"512 512\" "
                "-z \"300 300\" -o \"%g %g %g\" -n \"0 1 0\" --vup \"0 0 1\" -O %s -I %s "
                ">%s 2>&1",
                view512.sid_mm, view512.sdd_mm, iso.x(), iso.y(), iso.z(),
                (tmp / (name + "_drr")).c_str(), mha.c_str(), (tmp / "log.txt").c_str());
  int rc = 0;
  const double plastimatch = MedianMs(runs, [&] { rc = std::system(command); });
  if (rc != 0) {
    std::fprintf(stderr, "drr_bench: plastimatch failed (rc %d): %s\n", rc, command);
    return false;
  }
  const ImageF line_integrals = renderer.LineIntegrals(volume, view512, ours.exact);
  const double ours_max =
      *std::max_element(line_integrals.pixels.begin(), line_integrals.pixels.end());
  std::printf("%s: max line integral plastimatch %.3f, ours %.3f\n", name.c_str(),
              PfmMax(tmp / (name + "_drr0000.pfm")), ours_max);
  // plastimatch's own "Total time" (rendering without process start-up).
  std::ifstream log(tmp / "log.txt");
  std::string line;
  double internal_ms = -1;
  while (std::getline(log, line)) {
    const auto at = line.find("Total time:");
    if (at != std::string::npos) internal_ms = 1000.0 * std::atof(line.c_str() + at + 11);
  }
  if (internal_ms > 0) {
    rows.push_back({name + " 512x512 plastimatch drr -i exact (its Total time)", internal_ms,
                    Ratios(internal_ms, ours.auto512, ours.exact512)});
  }
  rows.push_back({name + " 512x512 plastimatch drr -i exact (process, incl. load)", plastimatch,
                  Ratios(plastimatch, ours.auto512, ours.exact512)});
  return true;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"drr_bench: DRR, JPEG and plastimatch timings"};
  std::string cranium = "/usr/share/doc/invesalius-examples/examples/Cranium.inv3";
  std::string pelvis = "data/ct/totalseg-example-ct/example_ct.nii.gz";
  int runs = 15;
  int plastimatch_runs = 3;
  int threads = 2;
  bool no_plastimatch = false;
  app.add_option("--head", cranium, "head CT (InVesalius Cranium.inv3)")->capture_default_str();
  app.add_option("--pelvis", pelvis, "pelvis CT")->capture_default_str();
  app.add_option("--runs", runs, "timed runs per case (median)")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--plastimatch-runs", plastimatch_runs,
                 "timed plastimatch runs (--no-plastimatch for none)")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--threads", threads, "render threads")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_flag("--no-plastimatch", no_plastimatch, "skip the plastimatch comparison");
  CLI11_PARSE(app, argc, argv);

  std::printf("hardware threads: %u, render threads: %d, runs: %d (median)\n",
              std::thread::hardware_concurrency(), threads, runs);
  std::vector<Row> rows;
  const CpuDrrRenderer renderer;
  const fs::path tmp = fs::temp_directory_path() / ("drr_bench_" + std::to_string(::getpid()));
  fs::create_directories(tmp);
  Image8 jpeg_input;
  for (const auto& [name, path] :
       {std::pair{std::string("head"), cranium}, std::pair{std::string("pelvis"), pelvis}}) {
    auto loaded = LoadVolume(path);
    if (!loaded.ok()) {
      std::fprintf(stderr, "drr_bench: %s\n", loaded.error().message.c_str());
      return 1;
    }
    const Ours ours = TimeOurs(renderer, name, *loaded, threads, runs, rows, &jpeg_input);
    TimeComposite(renderer, name, *loaded, threads, runs, rows);
    if (!no_plastimatch &&
        !TimePlastimatch(renderer, name, *loaded, ours, tmp, plastimatch_runs, rows)) {
      return 1;
    }
  }
  const double jpeg = MedianMs(runs * 4, [&] { (void)EncodeJpeg(jpeg_input, 90); });
  rows.push_back({"JPEG encode 512x512 gray q90 (TurboJPEG)", jpeg,
                  std::to_string(EncodeJpeg(jpeg_input, 90)->size()) + " bytes"});
  std::error_code ec;
  fs::remove_all(tmp, ec);

  std::printf("\n%-62s %10s  %s\n", "case", "median ms", "note");
  for (const Row& row : rows) {
    std::printf("%-62s %10.2f  %s\n", row.what.c_str(), row.ms, row.note.c_str());
  }
  return 0;
}
