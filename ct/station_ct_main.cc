// station-ct: inspect CT volumes, render virtual fluoroscopy at a C-arm angle
// with its view.json, and generate the hip phantom (spec section 5).
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include <CLI/CLI.hpp>
#include <chrono>
#include <cstdio>
#include <iostream>

#include "core/io/clock.h"
#include "ct/carm_geometry.h"
#include "ct/cpu_drr_renderer.h"
#include "ct/jpeg.h"
#include "ct/phantom.h"
#include "ct/volume_cache.h"
#include "ct/volume_io.h"

namespace {

namespace fs = std::filesystem;
using namespace station;

int Fail(const std::string& message) {
  std::fprintf(stderr, "station-ct: %s\n", message.c_str());
  return 1;
}

// The CT, through the decoded-volume cache in `cache` when one is given.
core::Result<ct::Volume> Load(const fs::path& ct_path, const fs::path& cache) {
  if (cache.empty()) return ct::LoadVolume(ct_path);
  ct::VolumeCacheOptions options;
  options.folder = cache;
  auto loaded = ct::LoadVolumeCached(ct_path, options);
  if (!loaded.ok()) return loaded.error();
  spdlog::info("cache: {}", ct::CacheOutcomeName(loaded->outcome));
  return std::move(loaded->volume);
}

int Info(const fs::path& ct_path, const fs::path& cache) {
  auto volume = Load(ct_path, cache);
  if (!volume.ok()) return Fail(volume.error().message);
  const auto& v = *volume;
  const auto [lo, hi] = v.HuRange();
  const Eigen::Vector3d extent = v.spacing_mm().cwiseProduct(v.dims().cast<double>());
  const Eigen::Vector3d centre = v.CentreMm();
  std::printf("source:      %s\n", v.source().c_str());
  std::printf("dims:        %d x %d x %d voxels\n", v.dims().x(), v.dims().y(), v.dims().z());
  std::printf("spacing:     %.4f x %.4f x %.4f mm\n", v.spacing_mm().x(), v.spacing_mm().y(),
              v.spacing_mm().z());
  std::printf("extent:      %.1f x %.1f x %.1f mm\n", extent.x(), extent.y(), extent.z());
  std::printf("HU range:    %.0f .. %.0f\n", static_cast<double>(lo), static_cast<double>(hi));
  std::printf("orientation: %s (i, j, k axes towards; patient LPS)\n", v.OrientationCode().c_str());
  std::printf("origin:      %.2f %.2f %.2f mm (LPS, centre of voxel 0,0,0)\n", v.origin_mm().x(),
              v.origin_mm().y(), v.origin_mm().z());
  std::printf("centre:      %.2f %.2f %.2f mm (LPS, default isocentre)\n", centre.x(), centre.y(),
              centre.z());
  return 0;
}

struct RenderArgs {
  fs::path ct, cache;
  double orbital = 0;
  double angular = 0;
  int width = 512;
  int height = 512;
  fs::path output;
  int quality = 90;
  bool no_collimator = false;
  double noise = 0;
  double mu_water = 0.0205;
};

int Render(const RenderArgs& args) {
  ct::CarmGeometry geometry;
  if (args.width < 16 || args.height < 16 || args.width > 4096 || args.height > 4096) {
    return Fail("--width and --height must be within 16..4096");
  }
  if (std::abs(args.angular) > 90) return Fail("--angular must be within -90..90 degrees");
  if (fs::is_directory(args.output)) return Fail(args.output.string() + ": is a folder");
  const fs::path dir = args.output.has_parent_path() ? args.output.parent_path() : fs::path(".");
  if (!fs::is_directory(dir)) return Fail(dir.string() + ": output folder does not exist");
  ct::DrrOptions options;
  options.collimator = !args.no_collimator;
  options.noise_photons = args.noise;
  options.mu_water_per_mm = args.mu_water;
  if (auto status = options.Validate(); !status.ok()) return Fail(status.error().message);

  auto start = std::chrono::steady_clock::now();
  spdlog::info("loading {}", args.ct.string());
  auto volume = Load(args.ct, args.cache);
  if (!volume.ok()) return Fail(volume.error().message);
  spdlog::info("loaded {} x {} x {} voxels in {:.0f} ms", volume->dims().x(), volume->dims().y(),
               volume->dims().z(), core::MsSince(start));
  const ct::ViewSpec spec{"render", "Render", args.orbital, args.angular};
  const ct::View view = ct::MakeView(geometry, spec, *volume, args.width, args.height);
  start = std::chrono::steady_clock::now();
  const ct::CpuDrrRenderer renderer;
  const ct::Image8 image = renderer.Render(*volume, view, options);
  spdlog::info("rendered {} x {} DRR in {:.0f} ms", args.width, args.height, core::MsSince(start));
  auto jpeg = ct::EncodeJpeg(image, args.quality);
  if (!jpeg.ok()) return Fail(jpeg.error().message);
  nlohmann::json json = ct::ViewJson(view);
  // view.json carries exactly the fields of spec section 5 (plus angles).
  json.erase("id");
  json.erase("label");
  const fs::path json_path = dir / "view.json";
  if (auto s = ct::WriteFileAtomically(args.output, *jpeg); !s.ok()) return Fail(s.error().message);
  if (auto s = ct::WriteFileAtomically(json_path, json.dump(2) + "\n"); !s.ok()) {
    std::error_code ec;
    fs::remove(args.output, ec);  // never leave half of the output
    return Fail(s.error().message);
  }
  spdlog::info("wrote {} and {}", args.output.string(), json_path.string());
  return 0;
}

int Phantom(const fs::path& out, const std::vector<double>& spacing) {
  ct::PhantomOptions options;
  options.spacing_mm = Eigen::Vector3d(spacing[0], spacing[1], spacing[2]);
  if (auto s = options.Validate(); !s.ok()) return Fail(s.error().message);
  std::error_code ec;
  fs::create_directories(out, ec);
  if (ec) return Fail(out.string() + ": cannot create folder: " + ec.message());
  auto start = std::chrono::steady_clock::now();
  spdlog::info("generating hip phantom at {} x {} x {} mm", spacing[0], spacing[1], spacing[2]);
  const ct::Phantom phantom = ct::MakeHipPhantom(options);
  spdlog::info("{} x {} x {} voxels in {:.0f} ms; writing DICOM", phantom.volume.dims().x(),
               phantom.volume.dims().y(), phantom.volume.dims().z(), core::MsSince(start));
  if (auto s = ct::WritePhantom(phantom, out); !s.ok()) return Fail(s.error().message);
  spdlog::info("wrote {0}/dicom ({1} slices), {0}/fiducials.json and {0}/targets.json",
               out.string(), phantom.volume.dims().z());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  spdlog::set_default_logger(spdlog::stderr_color_mt("station-ct"));
  CLI::App app{"station-ct: CT volumes and virtual fluoroscopy for the training station"};
  app.require_subcommand(1);

  fs::path info_ct, info_cache;
  const char* cache_help =
      "decoded-volume cache folder: a compressed CT is decoded once, then read at disk speed";
  auto* info = app.add_subcommand("info", "print dims, spacing, HU range and orientation");
  info->add_option("--ct", info_ct, "DICOM series folder, .nii/.nii.gz, .nrrd, .mha or .inv3")
      ->required();
  info->add_option("--cache", info_cache, cache_help);

  RenderArgs render_args;
  auto* render = app.add_subcommand(
      "render", "render a DRR at a C-arm angle; writes the JPEG and view.json beside it");
  render->add_option("--ct", render_args.ct, "CT volume (as for info)")->required();
  render->add_option("--cache", render_args.cache, cache_help);
  render->add_option("--orbital", render_args.orbital, "orbital angle, degrees (LAO +, RAO -)")
      ->required();
  render->add_option("--angular", render_args.angular, "angular angle, degrees (CRA +, CAU -)")
      ->required();
  render->add_option("--width", render_args.width, "image width, pixels")->capture_default_str();
  render->add_option("--height", render_args.height, "image height, pixels")->capture_default_str();
  render->add_option("-o,--output", render_args.output, "output JPEG path")->required();
  render->add_option("--quality", render_args.quality, "JPEG quality 1..100")
      ->check(CLI::Range(1, 100))
      ->capture_default_str();
  render->add_flag("--no-collimator", render_args.no_collimator, "no circular collimator mask");
  render->add_option("--noise", render_args.noise, "quantum noise: photons per pixel (0 = off)")
      ->check(CLI::NonNegativeNumber);
  render->add_option("--mu-water", render_args.mu_water, "mu of water, 1/mm (0.0205 ~ 60 keV)")
      ->capture_default_str();

  fs::path phantom_out;
  std::vector<double> spacing = {0.5, 0.5, 1.0};
  auto* phantom = app.add_subcommand("phantom", "write the hip phantom as a DICOM CT series");
  phantom
      ->add_option("-o,--output", phantom_out,
                   "output folder (gets dicom/, fiducials.json and targets.json)")
      ->required();
  phantom->add_option("--spacing", spacing, "voxel size 'x,y,z' mm (thesis: 0.15,0.15,1)")
      ->delimiter(',')
      ->expected(3);

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  try {
    if (*info) return Info(info_ct, info_cache);
    if (*render) return Render(render_args);
    if (*phantom) return Phantom(phantom_out, spacing);
  } catch (const std::exception& e) {
    return Fail(std::string("internal error: ") + e.what());
  }
  return 1;
}
