// MetaImage (.mha/.mhd) reader and writer: a small header parser plus zlib,
// following the MetaIO format description (ITK MetaImageIO conventions).
#include <zlib.h>

#include <cmath>
#include <cstring>
#include <fstream>
#include <initializer_list>
#include <map>
#include <sstream>

#include "ct/internal/loader_checks.h"
#include "ct/volume_io.h"

namespace station::ct {

namespace fs = std::filesystem;
using core::Fail;

namespace {

std::string Trim(std::string s) {
  const auto b = s.find_first_not_of(" \t\r\n");
  const auto e = s.find_last_not_of(" \t\r\n");
  return b == std::string::npos ? std::string() : s.substr(b, e - b + 1);
}

bool ParseNumbers(const std::string& text, std::size_t count, std::vector<double>* out) {
  std::istringstream in(text);
  out->clear();
  double v = 0;
  while (in >> v) out->push_back(v);
  return out->size() == count && in.eof();
}

// The header's `key = value` lines up to ElementDataFile; the stream is left
// at the first byte after it (LOCAL data starts there).
using Header = std::map<std::string, std::string>;

core::Result<Header> ReadHeader(std::istream& in, const std::string& name) {
  Header header;
  std::string line;
  for (int count = 0; count < 200 && std::getline(in, line); ++count) {
    const auto eq = line.find('=');
    if (eq == std::string::npos) return Fail(name + ": not a MetaImage header (line without '=')");
    const std::string key = Trim(line.substr(0, eq));
    header[key] = Trim(line.substr(eq + 1));
    if (key == "ElementDataFile") return header;
  }
  return Fail(name + ": MetaImage header has no ElementDataFile");
}

std::string Get(const Header& header, const std::string& key) {
  const auto it = header.find(key);
  return it == header.end() ? std::string() : it->second;
}

struct Geometry {
  Eigen::Vector3i dims;
  Eigen::Vector3d spacing = Eigen::Vector3d::Ones();
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();
  Eigen::Matrix3d direction = Eigen::Matrix3d::Identity();
};

// The first of `keys` the header has, parsed as `count` numbers into *v;
// false when none is there.
core::Result<bool> FirstOf(const Header& header, std::initializer_list<const char*> keys,
                           std::size_t count, const std::string& name, std::vector<double>* v) {
  for (const char* key : keys) {
    if (Get(header, key).empty()) continue;
    if (!ParseNumbers(Get(header, key), count, v)) return Fail(name + ": bad " + key);
    return true;
  }
  return false;
}

core::Result<Geometry> ParseGeometry(const Header& header, const std::string& name) {
  if (Get(header, "NDims") != "3") return Fail(name + ": MetaImage NDims must be 3");
  Geometry g;
  std::vector<double> v;
  if (!ParseNumbers(Get(header, "DimSize"), 3, &v)) return Fail(name + ": bad DimSize");
  for (int a = 0; a < 3; ++a) {
    if (v[a] < 1 || v[a] > 8192 || v[a] != std::floor(v[a])) return Fail(name + ": bad DimSize");
    g.dims[a] = static_cast<int>(v[a]);
  }
  std::string spacing_text = Get(header, "ElementSpacing");
  if (spacing_text.empty()) spacing_text = Get(header, "ElementSize");
  if (!spacing_text.empty()) {
    if (!ParseNumbers(spacing_text, 3, &v) || std::min({v[0], v[1], v[2]}) <= 0) {
      return Fail(name + ": bad ElementSpacing");
    }
    g.spacing << v[0], v[1], v[2];
  }
  auto origin = FirstOf(header, {"Offset", "Origin", "Position"}, 3, name, &v);
  if (!origin.ok()) return origin.error();
  if (*origin) g.origin << v[0], v[1], v[2];
  auto direction = FirstOf(header, {"TransformMatrix", "Rotation", "Orientation"}, 9, name, &v);
  if (!direction.ok()) return direction.error();
  if (*direction) {
    // Each consecutive triple is one axis' direction (ITK MetaImageIO).
    for (int a = 0; a < 3; ++a) g.direction.col(a) << v[3 * a], v[3 * a + 1], v[3 * a + 2];
  }
  // Written so that NaN fails too: finite entries near 1e200 overflow the
  // determinant to inf - inf (found by fuzz/volume_mha).
  if (!(std::abs(g.direction.determinant()) >= 1e-6)) {
    return Fail(name + ": degenerate TransformMatrix");
  }
  return g;
}

// Little-endian voxels of type T to float.
template <typename T>
void Convert(const char* raw, std::size_t n, float* hu) {
  for (std::size_t i = 0; i < n; ++i) {
    T value;
    std::memcpy(&value, raw + i * sizeof(T), sizeof(T));
    hu[i] = static_cast<float>(value);
  }
}

struct ElementType {
  const char* name;
  std::size_t bytes;
  void (*convert)(const char* raw, std::size_t n, float* hu);
};

constexpr ElementType kElementTypes[] = {
    {"MET_SHORT", 2, &Convert<std::int16_t>}, {"MET_USHORT", 2, &Convert<std::uint16_t>},
    {"MET_CHAR", 1, &Convert<std::int8_t>},   {"MET_UCHAR", 1, &Convert<std::uint8_t>},
    {"MET_INT", 4, &Convert<std::int32_t>},   {"MET_UINT", 4, &Convert<std::uint32_t>},
    {"MET_FLOAT", 4, &Convert<float>},        {"MET_DOUBLE", 8, &Convert<double>}};

core::Result<const ElementType*> ParseElementType(const Header& header, const std::string& name) {
  const std::string type = Get(header, "ElementType");
  const ElementType* element = nullptr;
  for (const ElementType& e : kElementTypes) {
    if (type == e.name) element = &e;
  }
  if (element == nullptr) return Fail(name + ": unsupported ElementType '" + type + "'");
  const std::string channels = Get(header, "ElementNumberOfChannels");
  if (!channels.empty() && channels != "1") return Fail(name + ": more than one channel per voxel");
  std::string msb = Get(header, "BinaryDataByteOrderMSB");
  if (msb.empty()) msb = Get(header, "ElementByteOrderMSB");
  if (msb == "True" || msb == "true")
    return Fail(name + ": big-endian MetaImage data not supported");
  return element;
}

// The raw voxel bytes (at least raw_size of them): LOCAL data from `in`, or
// the ElementDataFile beside `path`, inflated when CompressedData is set.
core::Result<std::string> ReadVoxelBytes(const Header& header, std::istream& in,
                                         const fs::path& path, std::size_t raw_size) {
  const std::string name = path.string();
  std::string stored;
  const std::string data_file = Get(header, "ElementDataFile");
  if (data_file == "LOCAL") {
    stored.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  } else {
    const fs::path data_path = path.parent_path() / data_file;
    // An empty name resolves to the folder, which ifstream opens and then
    // throws on reading (found by fuzz/volume_mha).
    if (auto regular = internal::RequireRegularFile(data_path); !regular.ok())
      return Fail(name + ": ElementDataFile: " + regular.error().message);
    std::ifstream data_in(data_path, std::ios::binary);
    if (!data_in) return Fail(name + ": cannot open data file " + data_path.string());
    stored.assign(std::istreambuf_iterator<char>(data_in), std::istreambuf_iterator<char>());
  }
  const std::string compressed = Get(header, "CompressedData");
  if (compressed != "True" && compressed != "true") {
    if (stored.size() < raw_size) {
      return Fail(name + ": truncated voxel data (" + std::to_string(stored.size()) + " of " +
                  std::to_string(raw_size) + " bytes)");
    }
    return stored;
  }
  // Deflate cannot exceed 1032:1 (zlib's technical details), so a DimSize
  // beyond that is refused before allocating it: a 100-byte file could
  // otherwise ask for terabytes (found by fuzz/volume_mha).
  constexpr std::size_t kMaxDeflateRatio = 1032;
  if (raw_size / kMaxDeflateRatio > stored.size()) {
    return Fail(name + ": compressed voxel data is too short for DimSize (" +
                std::to_string(stored.size()) + " bytes for " + std::to_string(raw_size) + ")");
  }
  std::string raw(raw_size, '\0');
  uLongf out_len = static_cast<uLongf>(raw_size);
  const int rc =
      uncompress(reinterpret_cast<Bytef*>(raw.data()), &out_len,
                 reinterpret_cast<const Bytef*>(stored.data()), static_cast<uLong>(stored.size()));
  if (rc != Z_OK || out_len != raw_size) {
    return Fail(name + ": compressed voxel data is corrupt or truncated");
  }
  return raw;
}

}  // namespace

core::Result<Volume> LoadMetaImage(const fs::path& path) {
  const std::string name = path.string();
  std::ifstream in(path, std::ios::binary);
  if (!in) return Fail(name + ": cannot open");
  auto header = ReadHeader(in, name);
  if (!header.ok()) return header.error();
  auto geometry = ParseGeometry(*header, name);
  if (!geometry.ok()) return geometry.error();
  auto element = ParseElementType(*header, name);
  if (!element.ok()) return element.error();
  const Eigen::Vector3i& dims = geometry->dims;
  const std::size_t n = std::size_t(dims.x()) * dims.y() * dims.z();
  auto raw = ReadVoxelBytes(*header, in, path, n * (*element)->bytes);
  if (!raw.ok()) return raw.error();
  std::vector<float> hu(n);
  (*element)->convert(raw->data(), n, hu.data());
  STATION_RETURN_IF_ERROR(internal::RequireFinite(hu, name));
  return Volume(dims, geometry->spacing, geometry->direction, geometry->origin, std::move(hu),
                name + " (MetaImage)");
}

core::Status WriteMetaImage(const Volume& volume, const fs::path& path) {
  std::ostringstream out;
  out.precision(17);
  const auto& d = volume.dims();
  const auto& s = volume.spacing_mm();
  const auto& o = volume.origin_mm();
  const auto& r = volume.direction();
  out << "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n"
      << "CompressedData = False\nTransformMatrix =";
  for (int a = 0; a < 3; ++a) out << ' ' << r(0, a) << ' ' << r(1, a) << ' ' << r(2, a);
  out << "\nOffset = " << o.x() << ' ' << o.y() << ' ' << o.z() << "\nCenterOfRotation = 0 0 0\n"
      << "AnatomicalOrientation = RAI\nElementSpacing = " << s.x() << ' ' << s.y() << ' ' << s.z()
      << "\nDimSize = " << d.x() << ' ' << d.y() << ' ' << d.z()
      << "\nElementType = MET_SHORT\nElementDataFile = LOCAL\n";
  std::string bytes = out.str();
  const std::size_t header = bytes.size();
  bytes.resize(header + volume.hu().size() * 2);
  for (std::size_t i = 0; i < volume.hu().size(); ++i) {
    const float clamped = std::clamp(std::round(volume.hu()[i]), -32768.0f, 32767.0f);
    const auto value = static_cast<std::int16_t>(clamped);
    std::memcpy(bytes.data() + header + 2 * i, &value, 2);
  }
  return WriteFileAtomically(path, bytes);
}

}  // namespace station::ct
