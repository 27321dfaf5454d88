// The decoded-volume cache: entry format, validation, atomic writes and the
// size bound.
//
// An entry is a little-endian header followed by the voxels as raw float32
// (exactly the loaded HU, so a hit is bit-identical to a decode):
//   "STCTVOL1" u32 format, u32 header_bytes, i32 dims[3], f64 spacing[3],
//   f64 direction[9] (column-major), f64 origin[3], u64 voxel_count,
//   u64 data_checksum, u32 key_bytes, u32 source_bytes, key, source,
//   u64 header_checksum, zero padding to header_bytes (a multiple of 64).
// No fsync: a torn or truncated entry after a crash fails the size or the
// checksum check and is rewritten, which is cheaper than syncing 30 MB on
// every first load.
#include "ct/volume_cache.h"

#include <fcntl.h>
#include <spdlog/spdlog.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <bit>
#include <cctype>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <vector>

#include "ct/volume_io.h"

namespace station::ct {

namespace fs = std::filesystem;
using core::Fail;

static_assert(std::endian::native == std::endian::little, "cache entries are little-endian");

namespace {

// Bump when a loader's output changes (HU, geometry or source text): every
// entry written before becomes a miss.
constexpr int kLoaderVersion = 1;
constexpr char kMagic[8] = {'S', 'T', 'C', 'T', 'V', 'O', 'L', '1'};
constexpr std::uint32_t kFormat = 1;
constexpr std::size_t kMaxHeaderBytes = 64 * 1024;
constexpr const char* kEntrySuffix = ".ctvol";

// FNV-1a, 64 bit: a stable hash for entry names and the header checksum.
std::uint64_t Fnv1a(std::string_view bytes, std::uint64_t hash = 14695981039346656037ull) {
  for (unsigned char c : bytes) {
    hash ^= c;
    hash *= 1099511628211ull;
  }
  return hash;
}

// A Fletcher-style checksum of the voxels' 32-bit words in 8 independent
// lanes (each lane's sum and sum of sums, so a flipped, swapped or zeroed
// block changes it); the lanes vectorise and it runs at memory speed. Fed in
// chunks whose sizes are multiples of kLanes but for the last.
class DataChecksum {
 public:
  static constexpr std::size_t kLanes = 8;
  void Add(const float* voxels, std::size_t n) {
    const auto word = [voxels](std::size_t i) { return std::bit_cast<std::uint32_t>(voxels[i]); };
    const std::size_t whole = n / kLanes * kLanes;
    for (std::size_t i = 0; i < whole; i += kLanes) {
      for (std::size_t l = 0; l < kLanes; ++l) {
        a_[l] += word(i + l);
        b_[l] += a_[l];
      }
    }
    for (std::size_t i = whole; i < n; ++i) tail_ = (tail_ ^ word(i)) * 0x100000001B3ull;
  }
  std::uint64_t Value() const {
    std::uint64_t h = tail_;
    for (std::size_t l = 0; l < kLanes; ++l) h = ((h ^ a_[l]) * 0x100000001B3ull) ^ b_[l];
    return h;
  }

 private:
  std::uint64_t a_[kLanes] = {}, b_[kLanes] = {};
  std::uint64_t tail_ = 0;
};

std::uint64_t ChecksumOf(const std::vector<float>& hu) {
  DataChecksum sum;
  sum.Add(hu.data(), hu.size());
  return sum.Value();
}

template <typename T>
void Put(std::string& out, const T& value) {
  out.append(reinterpret_cast<const char*>(&value), sizeof(T));
}

// Reads fixed fields off the front of a header; fails once past its end.
class Reader {
 public:
  explicit Reader(std::string_view bytes) : bytes_(bytes) {}
  template <typename T>
  bool Get(T& value) {
    if (pos_ + sizeof(T) > bytes_.size()) return false;
    std::memcpy(&value, bytes_.data() + pos_, sizeof(T));
    pos_ += sizeof(T);
    return true;
  }
  bool GetString(std::uint32_t n, std::string& value) {
    if (pos_ + n > bytes_.size()) return false;
    value.assign(bytes_.data() + pos_, n);
    pos_ += n;
    return true;
  }
  std::size_t pos() const { return pos_; }

 private:
  std::string_view bytes_;
  std::size_t pos_ = 0;
};

std::string EncodeHeader(const Volume& v, const std::string& key, std::uint64_t checksum) {
  std::string h(kMagic, sizeof(kMagic));
  Put(h, kFormat);
  Put(h, std::uint32_t{0});  // header_bytes, set below
  for (int a = 0; a < 3; ++a) Put(h, std::int32_t{v.dims()[a]});
  for (int a = 0; a < 3; ++a) Put(h, v.spacing_mm()[a]);
  for (int n = 0; n < 9; ++n) Put(h, v.direction().data()[n]);
  for (int a = 0; a < 3; ++a) Put(h, v.origin_mm()[a]);
  Put(h, static_cast<std::uint64_t>(v.VoxelCount()));
  Put(h, checksum);
  Put(h, static_cast<std::uint32_t>(key.size()));
  Put(h, static_cast<std::uint32_t>(v.source().size()));
  h += key;
  h += v.source();
  const std::uint32_t total =
      static_cast<std::uint32_t>((h.size() + sizeof(std::uint64_t) + 63) / 64 * 64);
  std::memcpy(h.data() + sizeof(kMagic) + sizeof(kFormat), &total, sizeof(total));
  Put(h, Fnv1a(h));
  h.resize(total, '\0');
  return h;
}

// What a valid header holds.
struct Header {
  std::uint32_t header_bytes = 0;
  Eigen::Vector3i dims;
  Eigen::Vector3d spacing, origin;
  Eigen::Matrix3d direction;
  std::uint64_t voxel_count = 0, checksum = 0;
  std::string key, source;
};

// The header's fields as written by EncodeHeader; error: what does not hold.
core::Result<Header> DecodeHeader(std::string_view bytes) {
  Reader r(bytes);
  char magic[sizeof(kMagic)];
  std::uint32_t format = 0, key_bytes = 0, source_bytes = 0;
  Header h;
  if (!r.Get(magic) || std::memcmp(magic, kMagic, sizeof(kMagic)) != 0) return Fail("not an entry");
  if (!r.Get(format) || format != kFormat) return Fail("entry format " + std::to_string(format));
  bool ok = r.Get(h.header_bytes);
  for (int a = 0; a < 3; ++a) ok = ok && r.Get(h.dims[a]);
  for (int a = 0; a < 3; ++a) ok = ok && r.Get(h.spacing[a]);
  for (int n = 0; n < 9; ++n) ok = ok && r.Get(h.direction.data()[n]);
  for (int a = 0; a < 3; ++a) ok = ok && r.Get(h.origin[a]);
  ok = ok && r.Get(h.voxel_count) && r.Get(h.checksum) && r.Get(key_bytes) && r.Get(source_bytes);
  ok = ok && r.GetString(key_bytes, h.key) && r.GetString(source_bytes, h.source);
  const std::size_t hashed = r.pos();
  std::uint64_t header_checksum = 0;
  if (!ok || !r.Get(header_checksum)) return Fail("truncated header");
  if (header_checksum != Fnv1a(bytes.substr(0, hashed))) return Fail("header checksum mismatch");
  return h;
}

// Whether the header describes a volume the Volume constructor accepts.
core::Status CheckGeometry(const Header& h) {
  if ((h.dims.array() <= 0).any() || (h.dims.array() > 65536).any()) return Fail("bad dimensions");
  if (!h.spacing.allFinite() || (h.spacing.array() <= 0).any()) return Fail("bad spacing");
  if (!h.origin.allFinite() || !h.direction.allFinite() ||
      std::abs(h.direction.determinant()) < 1e-6) {
    return Fail("bad orientation");
  }
  const auto count = std::uint64_t(h.dims.x()) * std::uint64_t(h.dims.y()) * h.dims.z();
  if (count != h.voxel_count) return Fail("voxel count does not match the dimensions");
  return core::OkStatus();
}

// Reads `n` bytes at `offset` into `out`, looping over short reads.
bool ReadFully(int fd, char* out, std::size_t n, off_t offset) {
  while (n > 0) {
    const ssize_t got = ::pread(fd, out, n, offset);
    if (got <= 0) return false;
    out += got;
    n -= static_cast<std::size_t>(got);
    offset += got;
  }
  return true;
}

bool WriteFully(int fd, const char* data, std::size_t n) {
  while (n > 0) {
    const ssize_t put = ::write(fd, data, n);
    if (put <= 0) return false;
    data += put;
    n -= static_cast<std::size_t>(put);
  }
  return true;
}

// Closes a file descriptor on scope exit.
struct Fd {
  int fd = -1;
  ~Fd() {
    if (fd >= 0) ::close(fd);
  }
};

// The volume in `entry` if it is valid for `key`; the error says why not
// (kNotFound when there is no entry).
core::Result<Volume> ReadEntry(const fs::path& entry, const std::string& key) {
  Fd f{::open(entry.c_str(), O_RDONLY | O_CLOEXEC)};
  if (f.fd < 0) return core::NotFound("no entry");
  struct stat st {};
  if (::fstat(f.fd, &st) != 0) return Fail("cannot stat the entry");
  const auto file_bytes = static_cast<std::uint64_t>(st.st_size);
  std::string head(std::min<std::uint64_t>(file_bytes, kMaxHeaderBytes), '\0');
  if (!ReadFully(f.fd, head.data(), head.size(), 0)) return Fail("cannot read the header");
  auto h = DecodeHeader(head);
  if (!h.ok()) return h.error();
  if (h->key != key) return Fail("stale (the source or the loader changed)");
  STATION_RETURN_IF_ERROR(CheckGeometry(*h));
  if (file_bytes != h->header_bytes + h->voxel_count * sizeof(float)) {
    return Fail("size " + std::to_string(file_bytes) + " bytes does not match its header");
  }
  // Read in 1 MiB chunks, each summed while it is still in the CPU cache.
  std::vector<float> hu(h->voxel_count);
  constexpr std::size_t kChunk = std::size_t{1} << 18;  // voxels, a multiple of kLanes
  DataChecksum sum;
  for (std::size_t at = 0; at < hu.size(); at += kChunk) {
    const std::size_t n = std::min(kChunk, hu.size() - at);
    const auto offset = static_cast<off_t>(h->header_bytes + at * sizeof(float));
    if (!ReadFully(f.fd, reinterpret_cast<char*>(hu.data() + at), n * sizeof(float), offset)) {
      return Fail("cannot read the voxels");
    }
    sum.Add(hu.data() + at, n);
  }
  if (sum.Value() != h->checksum) return Fail("voxel checksum mismatch");
  return Volume(h->dims, h->spacing, h->direction, h->origin, std::move(hu), h->source);
}

// Writes `volume` as `entry` through a temporary file renamed into place.
core::Status WriteEntry(const fs::path& entry, const Volume& volume, const std::string& key) {
  std::error_code ec;
  // Owner-only, like the rest of the data folder (the CT is patient data).
  if (fs::create_directories(entry.parent_path(), ec)) {
    fs::permissions(entry.parent_path(), fs::perms::owner_all, ec);
  }
  if (ec) return Fail("cannot create " + entry.parent_path().string() + ": " + ec.message());
  const fs::path tmp = entry.string() + ".tmp." + std::to_string(::getpid());
  const std::string header = EncodeHeader(volume, key, ChecksumOf(volume.hu()));
  {
    Fd f{::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0600)};
    if (f.fd < 0) return Fail("cannot create " + tmp.string() + ": " + std::strerror(errno));
    const auto* voxels = reinterpret_cast<const char*>(volume.hu().data());
    if (!WriteFully(f.fd, header.data(), header.size()) ||
        !WriteFully(f.fd, voxels, volume.hu().size() * sizeof(float))) {
      const std::string why = std::strerror(errno);
      fs::remove(tmp, ec);
      return Fail("cannot write " + tmp.string() + ": " + why);
    }
  }
  fs::rename(tmp, entry, ec);
  if (ec) {
    std::error_code ignored;
    fs::remove(tmp, ignored);
    return Fail("cannot rename " + tmp.string() + ": " + ec.message());
  }
  return core::OkStatus();
}

// Removes the least recently used entries beyond the bound, never `keep`.
void Prune(const fs::path& folder, const fs::path& keep, const VolumeCacheOptions& options) {
  struct Entry {
    fs::path path;
    fs::file_time_type used;
    std::uint64_t bytes;
  };
  std::vector<Entry> entries;
  std::error_code ec;
  const auto now = fs::file_time_type::clock::now();
  for (const auto& e : fs::directory_iterator(folder, ec)) {
    if (!e.is_regular_file(ec)) continue;
    // A temporary file an hour old was left by a process that died while
    // writing (a live write takes well under a second).
    if (e.path().string().find(std::string(kEntrySuffix) + ".tmp.") != std::string::npos) {
      if (now - e.last_write_time(ec) > std::chrono::hours(1) && fs::remove(e.path(), ec))
        spdlog::info("CT cache: removed {} (left by an interrupted write)", e.path().string());
      continue;
    }
    if (e.path().extension() != kEntrySuffix) continue;
    entries.push_back({e.path(), e.last_write_time(ec), e.file_size(ec)});
  }
  std::sort(entries.begin(), entries.end(), [&](const Entry& a, const Entry& b) {
    if ((a.path == keep) != (b.path == keep)) return a.path == keep;
    return a.used > b.used;
  });
  std::uint64_t total = 0;
  for (std::size_t n = 0; n < entries.size(); ++n) {
    total += entries[n].bytes;
    if (n == 0 || (total <= options.max_bytes && n < std::size_t(options.max_entries))) continue;
    if (fs::remove(entries[n].path, ec)) {
      spdlog::info("CT cache: removed {} (least recently used, over the bound)",
                   entries[n].path.string());
    }
  }
}

std::string LowerName(const fs::path& path) {
  std::string name = path.filename().string();
  std::transform(name.begin(), name.end(), name.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return name;
}

// The first KiB of a text header, lower-cased, without spaces.
std::string HeaderText(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::string text(4096, '\0');
  in.read(text.data(), static_cast<std::streamsize>(text.size()));
  text.resize(static_cast<std::size_t>(in.gcount()));
  std::string out;
  for (unsigned char c : text) {
    if (c != ' ' && c != '\t') out += static_cast<char>(std::tolower(c));
  }
  return out;
}

// The stat fields of one file that change when it is replaced or edited.
std::string FileStamp(const fs::path& file) {
  struct stat st {};
  if (::stat(file.c_str(), &st) != 0) return {};
  return std::to_string(st.st_size) + ":" + std::to_string(st.st_mtim.tv_sec) + "." +
         std::to_string(st.st_mtim.tv_nsec) + ":" + std::to_string(st.st_ino);
}

}  // namespace

core::Status VolumeCacheOptions::Validate() const {
  if (folder.empty()) return Fail("CT cache: folder is empty");
  if (max_entries < 1) return Fail("CT cache: max_entries must be at least 1");
  if (max_bytes == 0) return Fail("CT cache: max_bytes must be positive");
  return core::OkStatus();
}

const char* CacheOutcomeName(CacheOutcome outcome) {
  switch (outcome) {
    case CacheOutcome::kHit:
      return "hit";
    case CacheOutcome::kWritten:
      return "written";
    case CacheOutcome::kRewritten:
      return "rewritten";
    case CacheOutcome::kNotCached:
      return "not cached";
    case CacheOutcome::kUnavailable:
      return "unavailable";
  }
  return "?";
}

bool WorthCaching(const fs::path& source) {
  std::error_code ec;
  if (fs::is_directory(source, ec)) return true;
  const std::string name = LowerName(source);
  if (name.ends_with(".inv3") || name.ends_with(".nii.gz")) return true;
  if (name.ends_with(".nrrd") || name.ends_with(".nhdr")) {
    const std::string h = HeaderText(source);
    for (const char* e : {"encoding:gz", "encoding:bz"}) {
      if (h.find(e) != std::string::npos) return true;
    }
    return false;
  }
  if (name.ends_with(".mha") || name.ends_with(".mhd")) {
    return HeaderText(source).find("compresseddata=true") != std::string::npos;
  }
  return false;
}

core::Result<std::string> CacheKey(const fs::path& source) {
  std::error_code ec;
  const fs::path canonical = fs::canonical(source, ec);
  if (ec) return Fail(source.string() + ": " + ec.message());
  std::string key = "loader " + std::to_string(kLoaderVersion) + "\n" + canonical.string() + "\n";
  if (!fs::is_directory(canonical, ec)) return key + FileStamp(canonical) + "\n";
  // A series folder: every file's stamp, in name order (iteration order is
  // the file system's).
  std::vector<std::string> lines;
  for (const auto& e : fs::directory_iterator(canonical, ec)) {
    lines.push_back(e.path().filename().string() + " " + FileStamp(e.path()));
  }
  if (ec) return Fail(source.string() + ": " + ec.message());
  std::sort(lines.begin(), lines.end());
  for (const auto& line : lines) key += line + "\n";
  // The listing of a 600-slice series is long; its hash stands for it.
  return "loader " + std::to_string(kLoaderVersion) + "\n" + canonical.string() + "\nfolder " +
         std::to_string(lines.size()) + " " + std::to_string(Fnv1a(key)) + "\n";
}

fs::path CacheEntryPath(const fs::path& source, const VolumeCacheOptions& options) {
  std::error_code ec;
  fs::path canonical = fs::weakly_canonical(source, ec);
  if (ec) canonical = source;
  char name[32];
  std::snprintf(name, sizeof(name), "%016llx",
                static_cast<unsigned long long>(Fnv1a(canonical.string())));
  return options.folder / (std::string(name) + kEntrySuffix);
}

namespace {

// The miss path: decode the source, then write (or fail to write) the entry.
core::Result<CachedVolume> DecodeAndStore(const fs::path& source, const fs::path& entry,
                                          const std::string& key, const VolumeCacheOptions& options,
                                          CacheOutcome written, std::string detail) {
  auto volume = LoadVolume(source);
  if (!volume.ok()) return volume.error();
  const std::uint64_t bytes = static_cast<std::uint64_t>(volume->VoxelCount()) * sizeof(float);
  if (bytes > options.max_bytes) {
    spdlog::warn("CT cache: {} is {:.1f} MB decoded, over the cache's {:.1f} MB: not cached",
                 source.string(), double(bytes) * 1e-6, double(options.max_bytes) * 1e-6);
    return CachedVolume{std::move(volume).value(), CacheOutcome::kUnavailable, "over the bound"};
  }
  if (auto s = WriteEntry(entry, *volume, key); !s.ok()) {
    spdlog::warn("CT cache: {}; loading {} from the source each time", s.error().message,
                 source.string());
    return CachedVolume{std::move(volume).value(), CacheOutcome::kUnavailable, s.error().message};
  }
  spdlog::info("CT cache: wrote {} ({:.1f} MB) for {}", entry.string(), double(bytes) * 1e-6,
               source.string());
  Prune(options.folder, entry, options);
  return CachedVolume{std::move(volume).value(), written, std::move(detail)};
}

}  // namespace

core::Result<CachedVolume> LoadVolumeCached(const fs::path& source,
                                            const VolumeCacheOptions& options) {
  STATION_RETURN_IF_ERROR(options.Validate());
  if (!WorthCaching(source)) {
    auto volume = LoadVolume(source);
    if (!volume.ok()) return volume.error();
    return CachedVolume{std::move(volume).value(), CacheOutcome::kNotCached, ""};
  }
  auto key = CacheKey(source);
  if (!key.ok()) return LoadVolume(source).error();  // LoadVolume names the problem
  const fs::path entry = CacheEntryPath(source, options);
  auto cached = ReadEntry(entry, *key);
  if (cached.ok()) {
    std::error_code ec;  // the entry's time is its last use, for Prune
    fs::last_write_time(entry, fs::file_time_type::clock::now(), ec);
    return CachedVolume{std::move(cached).value(), CacheOutcome::kHit, ""};
  }
  if (cached.error().code == core::ErrorCode::kNotFound) {
    return DecodeAndStore(source, entry, *key, options, CacheOutcome::kWritten, "");
  }
  spdlog::warn("CT cache: {} is not used for {}: {}; decoding the source and rewriting it",
               entry.string(), source.string(), cached.error().message);
  return DecodeAndStore(source, entry, *key, options, CacheOutcome::kRewritten,
                        cached.error().message);
}

}  // namespace station::ct
