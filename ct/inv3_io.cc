// InVesalius 3 project reader: walks the gzipped tar (POSIX ustar headers)
// with zlib, reads main.plist for the matrix geometry, then matrix.dat.
#include <zlib.h>

#include <cmath>
#include <cstring>
#include <memory>
#include <regex>

#include "ct/internal/loader_checks.h"
#include "ct/volume_io.h"

namespace station::ct {

namespace fs = std::filesystem;
using core::Fail;

namespace {

constexpr std::size_t kTarBlock = 512;

struct GzCloser {
  void operator()(gzFile_s* f) const { gzclose(f); }
};

// Reads exactly `size` bytes; false on a short read (truncated archive).
bool ReadExact(gzFile file, char* buffer, std::size_t size) {
  std::size_t done = 0;
  while (done < size) {
    const unsigned chunk = static_cast<unsigned>(std::min<std::size_t>(size - done, 1u << 30));
    const int got = gzread(file, buffer + done, chunk);
    if (got <= 0) return false;
    done += static_cast<std::size_t>(got);
  }
  return true;
}

bool Skip(gzFile file, std::size_t size) {
  std::vector<char> scratch(64 * 1024);
  while (size > 0) {
    const std::size_t chunk = std::min(size, scratch.size());
    if (!ReadExact(file, scratch.data(), chunk)) return false;
    size -= chunk;
  }
  return true;
}

// The <dict> value that follows <key>name</key> at the top level of `plist`
// is found by text search: main.plist is small and machine-written.
std::string ValueAfterKey(const std::string& plist, const std::string& key, std::size_t from = 0) {
  const std::string tag = std::string("<key>") + key + "</key>";
  const auto pos = plist.find(tag, from);
  if (pos == std::string::npos) return {};
  const auto start = pos + tag.size();
  // The value runs until the next <key> at any level or the end of an array.
  auto end = plist.find("</array>", start);
  const auto next_key = plist.find("<key>", start);
  if (end == std::string::npos || (next_key != std::string::npos && next_key < end)) end = next_key;
  return plist.substr(start, end == std::string::npos ? std::string::npos : end - start);
}

std::vector<double> Numbers(const std::string& text) {
  static const std::regex kNumber(R"(<(integer|real)>\s*([-+0-9.eE]+)\s*</(integer|real)>)");
  std::vector<double> out;
  for (auto it = std::sregex_iterator(text.begin(), text.end(), kNumber);
       it != std::sregex_iterator(); ++it) {
    out.push_back(std::strtod((*it)[2].str().c_str(), nullptr));
  }
  return out;
}

// One ustar entry: its file name (without folders), size and size padded
// to whole blocks.
struct TarEntry {
  std::string base;
  unsigned long long size = 0;
  std::size_t padded = 0;
};

core::Result<TarEntry> ParseTarHeader(const char* header, const std::string& name) {
  if (std::memcmp(header + 257, "ustar", 5) != 0) {
    return Fail(name + ": not an InVesalius project (not a tar archive inside the gzip)");
  }
  std::string entry(header, strnlen(header, 100));
  const std::string prefix(header + 345, strnlen(header + 345, 155));
  if (!prefix.empty()) entry = prefix + "/" + entry;
  const std::string size_text(header + 124, strnlen(header + 124, 12));
  char* end = nullptr;
  TarEntry out;
  out.size = std::strtoull(size_text.c_str(), &end, 8);
  if (end == size_text.c_str()) return Fail(name + ": corrupt tar header for " + entry);
  out.padded = (out.size + kTarBlock - 1) / kTarBlock * kTarBlock;
  out.base = fs::path(entry).filename().string();
  return out;
}

// The matrix shape (x, y, z voxels) and spacing (mm) of main.plist.
core::Status ParsePlist(const std::string& plist, const std::string& name, Eigen::Vector3i* dims,
                        Eigen::Vector3d* spacing) {
  const auto matrix_pos = plist.find("<key>matrix</key>");
  if (matrix_pos == std::string::npos) return Fail(name + ": main.plist has no matrix entry");
  const std::vector<double> shape = Numbers(ValueAfterKey(plist, "shape", matrix_pos));
  const std::string dtype = ValueAfterKey(plist, "dtype", matrix_pos);
  const std::vector<double> sp = Numbers(ValueAfterKey(plist, "spacing"));
  if (shape.size() != 3 || sp.size() != 3) {
    return Fail(name + ": main.plist lacks a 3-value matrix shape or spacing");
  }
  if (dtype.find("int16") == std::string::npos || dtype.find("uint16") != std::string::npos) {
    return Fail(name + ": matrix dtype is not int16");
  }
  // numpy shape is (z, y, x).
  for (int a = 0; a < 3; ++a) {
    const double extent = shape[2 - static_cast<std::size_t>(a)];
    if (extent < 1 || extent > 8192) return Fail(name + ": bad matrix shape");
    (*dims)[a] = static_cast<int>(extent);
    if (!(sp[static_cast<std::size_t>(a)] > 0)) return Fail(name + ": bad spacing");
    (*spacing)[a] = sp[static_cast<std::size_t>(a)];
  }
  return core::OkStatus();
}

// The volume from matrix.dat (raw int16 HU, z-major), `size` bytes at the
// archive's current position.
core::Result<Volume> ReadMatrix(gzFile file, unsigned long long size, const Eigen::Vector3i& dims,
                                const Eigen::Vector3d& spacing, const std::string& name) {
  const std::size_t n = std::size_t(dims.x()) * dims.y() * dims.z();
  if (size != n * 2) {
    return Fail(name + ": matrix.dat holds " + std::to_string(size) + " bytes, expected " +
                std::to_string(n * 2) + " for the shape in main.plist");
  }
  std::vector<std::int16_t> raw(n);
  if (!ReadExact(file, reinterpret_cast<char*>(raw.data()), n * 2)) {
    return Fail(name + ": truncated in matrix.dat");
  }
  std::vector<float> hu(raw.begin(), raw.end());
  // InVesalius stores axial slices with rows running posterior to
  // anterior (it flips DICOM rows for VTK), slices inferior to superior.
  Eigen::Matrix3d direction = Eigen::Matrix3d::Identity();
  direction(1, 1) = -1.0;
  const Eigen::Vector3d half_extent =
      direction * spacing.cwiseProduct(dims.cast<double>() - Eigen::Vector3d::Ones()) * 0.5;
  return Volume(dims, spacing, direction, -half_extent, std::move(hu), name + " (InVesalius)");
}

}  // namespace

core::Result<Volume> LoadInv3(const fs::path& path) {
  const std::string name = path.string();
  STATION_RETURN_IF_ERROR(internal::RequireRegularFile(path));
  std::unique_ptr<gzFile_s, GzCloser> file(gzopen(name.c_str(), "rb"));
  if (!file) return Fail(name + ": cannot open");
  gzbuffer(file.get(), 256 * 1024);

  std::string plist;
  Eigen::Vector3i dims(0, 0, 0);
  Eigen::Vector3d spacing(0, 0, 0);
  const std::string matrix_name = "matrix.dat";
  char header[kTarBlock];
  while (true) {
    if (!ReadExact(file.get(), header, kTarBlock)) {
      return Fail(name + ": truncated or not a gzipped tar archive (no matrix.dat found)");
    }
    if (header[0] == '\0') return Fail(name + ": archive has no " + matrix_name);
    auto entry = ParseTarHeader(header, name);
    if (!entry.ok()) return entry.error();
    if (entry->base == "main.plist") {
      if (entry->size > (1u << 20)) return Fail(name + ": main.plist is implausibly large");
      plist.resize(entry->size);
      if (!ReadExact(file.get(), plist.data(), entry->size) ||
          !Skip(file.get(), entry->padded - entry->size)) {
        return Fail(name + ": truncated in main.plist");
      }
      STATION_RETURN_IF_ERROR(ParsePlist(plist, name, &dims, &spacing));
      continue;
    }
    if (entry->base == matrix_name) {
      if (plist.empty()) return Fail(name + ": matrix.dat comes before main.plist");
      return ReadMatrix(file.get(), entry->size, dims, spacing, name);
    }
    if (!Skip(file.get(), entry->padded)) return Fail(name + ": truncated archive");
  }
}

}  // namespace station::ct
