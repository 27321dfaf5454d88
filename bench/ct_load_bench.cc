// Cold CT load against the cost of its bytes: LoadVolume's median time per
// volume beside a warm-cache read of the same file(s) and, for gzip files,
// zlib inflating the whole stream (the floor a compressed format allows).
// With --cache DIR, also the decoded-volume cache (ct/volume_cache.h): the
// first load (decode + write the entry) and a cached load beside a warm read
// of the entry's bytes (what `cat ENTRY > /dev/null` costs).
//   ct_load_bench [--runs N] [--cache DIR] [PATH...]
#include <spdlog/spdlog.h>
#include <zlib.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "ct/volume_cache.h"
#include "ct/volume_io.h"

namespace {

namespace fs = std::filesystem;

double CpuMs() {
  timespec t{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) * 1e3 + static_cast<double>(t.tv_nsec) * 1e-6;
}

double WallMs() {
  return std::chrono::duration<double, std::milli>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

struct Sample {
  double wall_ms = 0, cpu_ms = 0;
};

// Median wall and CPU time of `runs` calls of `f`.
template <typename F>
Sample Median(int runs, F&& f) {
  std::vector<double> wall, cpu;
  for (int r = 0; r < runs; ++r) {
    const double w0 = WallMs(), c0 = CpuMs();
    f();
    wall.push_back(WallMs() - w0);
    cpu.push_back(CpuMs() - c0);
  }
  std::sort(wall.begin(), wall.end());
  std::sort(cpu.begin(), cpu.end());
  return {wall[wall.size() / 2], cpu[cpu.size() / 2]};
}

std::vector<fs::path> FilesOf(const fs::path& path) {
  if (!fs::is_directory(path)) return {path};
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(path))
    if (e.is_regular_file()) files.push_back(e.path());
  return files;
}

// The file in one read (what a loader at disk speed would cost).
std::string ReadFile(const fs::path& file) {
  std::string bytes(fs::file_size(file), '\0');
  std::ifstream in(file, std::ios::binary);
  in.read(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  return bytes;
}

// Bytes inflated from the gzip stream `bytes` (0 when it is not one).
size_t InflateAll(const std::string& bytes, std::vector<unsigned char>& out) {
  z_stream z{};
  if (inflateInit2(&z, 16 + MAX_WBITS) != Z_OK) return 0;
  z.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(bytes.data()));
  z.avail_in = static_cast<uInt>(bytes.size());
  size_t total = 0;
  int status = Z_OK;
  while (status == Z_OK) {
    z.next_out = out.data();
    z.avail_out = static_cast<uInt>(out.size());
    status = inflate(&z, Z_NO_FLUSH);
    total += out.size() - z.avail_out;
  }
  inflateEnd(&z);
  return status == Z_STREAM_END ? total : 0;
}

// The cache's first and cached loads of `path` against reading its entry.
bool TimeCache(const fs::path& path, int runs, const fs::path& cache) {
  station::ct::VolumeCacheOptions options;
  options.folder = cache;
  const fs::path entry = station::ct::CacheEntryPath(path, options);
  bool ok = true;
  const Sample first = Median(runs, [&] {
    std::error_code ec;
    fs::remove(entry, ec);
    auto v = station::ct::LoadVolumeCached(path, options);
    ok = ok && v.ok() && v->outcome == station::ct::CacheOutcome::kWritten;
  });
  const Sample hit = Median(runs, [&] {
    auto v = station::ct::LoadVolumeCached(path, options);
    ok = ok && v.ok() && v->outcome == station::ct::CacheOutcome::kHit;
  });
  if (!ok) {
    std::fprintf(stderr, "ct_load_bench: %s: the cache did not write and then hit\n",
                 path.string().c_str());
    return false;
  }
  const Sample read = Median(runs, [&] { (void)ReadFile(entry); });
  std::printf("  cache: first load (decode + write) %8.1f ms wall %8.1f ms CPU\n", first.wall_ms,
              first.cpu_ms);
  std::printf("  cache: cached load                 %8.1f ms wall %8.1f ms CPU\n", hit.wall_ms,
              hit.cpu_ms);
  std::printf("  cache: read the entry, warm        %8.1f ms wall %8.1f ms CPU (%.1f MB)\n",
              read.wall_ms, read.cpu_ms, static_cast<double>(fs::file_size(entry)) / 1e6);
  return true;
}

bool Time(const fs::path& path, int runs, const fs::path& cache) {
  auto first = station::ct::LoadVolume(path);  // also warms the page cache
  if (!first.ok()) {
    std::fprintf(stderr, "ct_load_bench: %s\n", first.error().message.c_str());
    return false;
  }
  const auto files = FilesOf(path);
  size_t bytes = 0;
  for (const auto& f : files) bytes += fs::file_size(f);
  const Sample load = Median(runs, [&] { (void)station::ct::LoadVolume(path); });
  const Sample read = Median(runs, [&] {
    for (const auto& f : files) (void)ReadFile(f);
  });
  std::printf("%s (%dx%dx%d, %zu file(s), %.1f MB)\n", path.string().c_str(), first->dims().x(),
              first->dims().y(), first->dims().z(), files.size(), static_cast<double>(bytes) / 1e6);
  std::printf("  LoadVolume                  %8.1f ms wall %8.1f ms CPU\n", load.wall_ms,
              load.cpu_ms);
  std::printf("  read the file(s), warm      %8.1f ms wall %8.1f ms CPU\n", read.wall_ms,
              read.cpu_ms);
  if (files.size() == 1) {
    const std::string data = ReadFile(files[0]);
    std::vector<unsigned char> out(1 << 20);
    size_t inflated = 0;
    const Sample inflate = Median(runs, [&] { inflated = InflateAll(data, out); });
    if (inflated > 0) {
      std::printf("  zlib inflate, whole stream  %8.1f ms wall %8.1f ms CPU (%.1f MB out)\n",
                  inflate.wall_ms, inflate.cpu_ms, static_cast<double>(inflated) / 1e6);
    }
  }
  return cache.empty() || TimeCache(path, runs, cache);
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"ct_load_bench: CT load time against reading and inflating its bytes"};
  int runs = 7;
  std::vector<std::string> paths = {"/usr/share/doc/invesalius-examples/examples/Cranium.inv3",
                                    "data/ct/totalseg-example-ct/example_ct.nii.gz",
                                    "data/ct/totalseg-example-ct/dicom-upper-abdomen-slab"};
  app.add_option("--runs", runs, "loads per volume (median)")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  std::string cache;
  app.add_option("--cache", cache, "also time the decoded-volume cache in this folder");
  app.add_option("paths", paths, "volumes (as for station-ct info)");
  CLI11_PARSE(app, argc, argv);
  spdlog::set_level(spdlog::level::warn);  // not a line per cache write
  for (const auto& p : paths) {
    if (!Time(p, runs, cache)) return 1;
  }
  return 0;
}
