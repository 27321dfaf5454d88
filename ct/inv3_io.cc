// InVesalius 3 project reader: maps the file, walks the gzipped tar (POSIX
// ustar headers) inflating with zlib, reads main.plist for the matrix
// geometry, then matrix.dat.
#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <cerrno>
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

// A gzip file held in memory, inflated in order by zlib straight into the
// caller's buffers (no intermediate copy of the archive).
class Inflater {
 public:
  Inflater(const unsigned char* data, std::size_t size) : next_(data), left_(size) {
    ok_ = inflateInit2(&z_, 16 + MAX_WBITS) == Z_OK;  // 16: a gzip header, not zlib
  }
  ~Inflater() {
    if (ok_) inflateEnd(&z_);
  }
  Inflater(const Inflater&) = delete;
  Inflater& operator=(const Inflater&) = delete;

  // Inflates exactly `size` bytes into `out`; false when the stream ends or
  // is corrupt before (a truncated or damaged archive).
  bool Read(void* out, std::size_t size) {
    auto* at = static_cast<Bytef*>(out);
    while (ok_ && size > 0) {
      const auto chunk = static_cast<uInt>(std::min<std::size_t>(size, 1u << 30));
      z_.next_out = at;
      z_.avail_out = chunk;
      while (z_.avail_out > 0) {
        if (z_.avail_in == 0) Refill();
        const int status = inflate(&z_, Z_NO_FLUSH);
        if (status == Z_STREAM_END && z_.avail_out > 0) return false;
        if (status != Z_OK && status != Z_STREAM_END) return false;  // also no input left
      }
      at += chunk;
      size -= chunk;
    }
    return ok_;
  }

  bool Skip(std::size_t size) {
    while (size > 0) {
      const std::size_t chunk = std::min(size, scratch_.size());
      if (!Read(scratch_.data(), chunk)) return false;
      size -= chunk;
    }
    return true;
  }

 private:
  // zlib takes at most 4 GiB of input a call.
  void Refill() {
    const auto chunk = static_cast<uInt>(std::min<std::size_t>(left_, 1u << 30));
    z_.next_in = const_cast<Bytef*>(next_);
    z_.avail_in = chunk;
    next_ += chunk;
    left_ -= chunk;
  }

  z_stream z_{};
  const unsigned char* next_;
  std::size_t left_;
  bool ok_ = false;
  std::vector<unsigned char> scratch_ = std::vector<unsigned char>(64 * 1024);
};

// The file mapped read-only and prefaulted from the page cache: the archive
// is inflated from there with no copy of the compressed bytes (a read into
// a buffer cost a 19 MB copy and as many freshly zeroed pages).
class MappedFile {
 public:
  static core::Result<std::unique_ptr<MappedFile>> Open(const fs::path& path) {
    const std::string name = path.string();
    const int fd = ::open(name.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) return Fail(name + ": cannot open: " + std::strerror(errno));
    std::unique_ptr<MappedFile> file(new MappedFile(fd));
    struct stat st {};
    if (::fstat(fd, &st) != 0) return Fail(name + ": cannot read: " + std::strerror(errno));
    if (st.st_size == 0) return Fail(name + ": empty file, not a gzipped tar archive");
    void* at = ::mmap(nullptr, static_cast<std::size_t>(st.st_size), PROT_READ,
                      MAP_PRIVATE | MAP_POPULATE, fd, 0);
    if (at == MAP_FAILED) return Fail(name + ": cannot map: " + std::strerror(errno));
    file->data_ = static_cast<const unsigned char*>(at);
    file->size_ = static_cast<std::size_t>(st.st_size);
    return file;
  }
  ~MappedFile() {
    if (data_ != nullptr) ::munmap(const_cast<unsigned char*>(data_), size_);
    ::close(fd_);
  }
  MappedFile(const MappedFile&) = delete;
  MappedFile& operator=(const MappedFile&) = delete;

  const unsigned char* data() const { return data_; }
  std::size_t size() const { return size_; }

 private:
  explicit MappedFile(int fd) : fd_(fd) {}
  int fd_;
  const unsigned char* data_ = nullptr;
  std::size_t size_ = 0;
};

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
// archive's current position. Inflated in cache-sized chunks, each converted
// to float as it comes: one pass, no zero-filled or whole-volume int16 copy.
core::Result<Volume> ReadMatrix(Inflater& archive, unsigned long long size,
                                std::size_t compressed_size, const Eigen::Vector3i& dims,
                                const Eigen::Vector3d& spacing, const std::string& name) {
  const std::size_t n = std::size_t(dims.x()) * dims.y() * dims.z();
  if (size != n * 2) {
    return Fail(name + ": matrix.dat holds " + std::to_string(size) + " bytes, expected " +
                std::to_string(n * 2) + " for the shape in main.plist");
  }
  // Deflate expands at most 1032:1: a larger claim is a truncated file, found
  // before allocating for it.
  if (n * 2 / 1032 > compressed_size) return Fail(name + ": truncated in matrix.dat");
  std::vector<float> hu;
  hu.reserve(n);
  std::vector<std::int16_t> chunk(32 * 1024);
  for (std::size_t done = 0; done < n;) {
    const std::size_t count = std::min(chunk.size(), n - done);
    if (!archive.Read(chunk.data(), count * 2)) return Fail(name + ": truncated in matrix.dat");
    hu.insert(hu.end(), chunk.begin(), chunk.begin() + static_cast<std::ptrdiff_t>(count));
    done += count;
  }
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
  auto file = MappedFile::Open(path);
  if (!file.ok()) return file.error();
  const std::size_t compressed_size = (*file)->size();
  Inflater archive((*file)->data(), compressed_size);

  std::string plist;
  Eigen::Vector3i dims(0, 0, 0);
  Eigen::Vector3d spacing(0, 0, 0);
  const std::string matrix_name = "matrix.dat";
  char header[kTarBlock];
  while (true) {
    if (!archive.Read(header, kTarBlock)) {
      return Fail(name + ": truncated or not a gzipped tar archive (no matrix.dat found)");
    }
    if (header[0] == '\0') return Fail(name + ": archive has no " + matrix_name);
    auto entry = ParseTarHeader(header, name);
    if (!entry.ok()) return entry.error();
    if (entry->base == "main.plist") {
      if (entry->size > (1u << 20)) return Fail(name + ": main.plist is implausibly large");
      plist.resize(entry->size);
      if (!archive.Read(plist.data(), entry->size) || !archive.Skip(entry->padded - entry->size)) {
        return Fail(name + ": truncated in main.plist");
      }
      STATION_RETURN_IF_ERROR(ParsePlist(plist, name, &dims, &spacing));
      continue;
    }
    if (entry->base == matrix_name) {
      if (plist.empty()) return Fail(name + ": matrix.dat comes before main.plist");
      return ReadMatrix(archive, entry->size, compressed_size, dims, spacing, name);
    }
    if (!archive.Skip(entry->padded)) return Fail(name + ": truncated archive");
  }
}

}  // namespace station::ct
