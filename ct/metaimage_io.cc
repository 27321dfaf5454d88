// MetaImage (.mha/.mhd) reader and writer: a small header parser plus zlib,
// following the MetaIO format description (ITK MetaImageIO conventions).
#include <zlib.h>

#include <cmath>
#include <cstring>
#include <fstream>
#include <map>
#include <sstream>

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

}  // namespace

core::Result<Volume> LoadMetaImage(const fs::path& path) {
  const std::string name = path.string();
  std::ifstream in(path, std::ios::binary);
  if (!in) return Fail(name + ": cannot open");
  std::map<std::string, std::string> header;
  std::string line;
  bool found_data = false;
  for (int count = 0; count < 200 && std::getline(in, line); ++count) {
    const auto eq = line.find('=');
    if (eq == std::string::npos) return Fail(name + ": not a MetaImage header (line without '=')");
    const std::string key = Trim(line.substr(0, eq));
    header[key] = Trim(line.substr(eq + 1));
    if (key == "ElementDataFile") {
      found_data = true;
      break;
    }
  }
  if (!found_data) return Fail(name + ": MetaImage header has no ElementDataFile");
  auto get = [&](const std::string& key) -> std::string {
    const auto it = header.find(key);
    return it == header.end() ? std::string() : it->second;
  };
  if (get("NDims") != "3") return Fail(name + ": MetaImage NDims must be 3");
  std::vector<double> v;
  if (!ParseNumbers(get("DimSize"), 3, &v)) return Fail(name + ": bad DimSize");
  Eigen::Vector3i dims;
  for (int a = 0; a < 3; ++a) {
    if (v[a] < 1 || v[a] > 8192 || v[a] != std::floor(v[a])) return Fail(name + ": bad DimSize");
    dims[a] = static_cast<int>(v[a]);
  }
  Eigen::Vector3d spacing(1, 1, 1);
  std::string spacing_text = get("ElementSpacing");
  if (spacing_text.empty()) spacing_text = get("ElementSize");
  if (!spacing_text.empty()) {
    if (!ParseNumbers(spacing_text, 3, &v) || std::min({v[0], v[1], v[2]}) <= 0) {
      return Fail(name + ": bad ElementSpacing");
    }
    spacing << v[0], v[1], v[2];
  }
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();
  for (const char* key : {"Offset", "Origin", "Position"}) {
    if (!get(key).empty()) {
      if (!ParseNumbers(get(key), 3, &v)) return Fail(name + ": bad " + key);
      origin << v[0], v[1], v[2];
      break;
    }
  }
  Eigen::Matrix3d direction = Eigen::Matrix3d::Identity();
  for (const char* key : {"TransformMatrix", "Rotation", "Orientation"}) {
    if (!get(key).empty()) {
      if (!ParseNumbers(get(key), 9, &v)) return Fail(name + ": bad " + key);
      // Each consecutive triple is one axis' direction (ITK MetaImageIO).
      for (int a = 0; a < 3; ++a) direction.col(a) << v[3 * a], v[3 * a + 1], v[3 * a + 2];
      break;
    }
  }
  if (std::abs(direction.determinant()) < 1e-6) return Fail(name + ": degenerate TransformMatrix");

  const std::string type = get("ElementType");
  int bytes = 0;
  if (type == "MET_SHORT" || type == "MET_USHORT")
    bytes = 2;
  else if (type == "MET_CHAR" || type == "MET_UCHAR")
    bytes = 1;
  else if (type == "MET_INT" || type == "MET_UINT" || type == "MET_FLOAT")
    bytes = 4;
  else if (type == "MET_DOUBLE")
    bytes = 8;
  else
    return Fail(name + ": unsupported ElementType '" + type + "'");
  if (!get("ElementNumberOfChannels").empty() && get("ElementNumberOfChannels") != "1") {
    return Fail(name + ": more than one channel per voxel");
  }
  std::string msb = get("BinaryDataByteOrderMSB");
  if (msb.empty()) msb = get("ElementByteOrderMSB");
  if (msb == "True" || msb == "true")
    return Fail(name + ": big-endian MetaImage data not supported");

  const std::size_t n = std::size_t(dims.x()) * dims.y() * dims.z();
  const std::size_t raw_size = n * static_cast<std::size_t>(bytes);
  std::string stored;
  const std::string data_file = get("ElementDataFile");
  if (data_file == "LOCAL") {
    stored.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  } else {
    const fs::path data_path = path.parent_path() / data_file;
    std::ifstream data_in(data_path, std::ios::binary);
    if (!data_in) return Fail(name + ": cannot open data file " + data_path.string());
    stored.assign(std::istreambuf_iterator<char>(data_in), std::istreambuf_iterator<char>());
  }
  std::string raw;
  const std::string compressed = get("CompressedData");
  if (compressed == "True" || compressed == "true") {
    raw.resize(raw_size);
    uLongf out_len = static_cast<uLongf>(raw_size);
    const int rc = uncompress(reinterpret_cast<Bytef*>(raw.data()), &out_len,
                              reinterpret_cast<const Bytef*>(stored.data()),
                              static_cast<uLong>(stored.size()));
    if (rc != Z_OK || out_len != raw_size) {
      return Fail(name + ": compressed voxel data is corrupt or truncated");
    }
  } else {
    if (stored.size() < raw_size) {
      return Fail(name + ": truncated voxel data (" + std::to_string(stored.size()) + " of " +
                  std::to_string(raw_size) + " bytes)");
    }
    raw = std::move(stored);
  }
  std::vector<float> hu(n);
  auto convert = [&](auto tag) {
    using T = decltype(tag);
    for (std::size_t i = 0; i < n; ++i) {
      T value;
      std::memcpy(&value, raw.data() + i * sizeof(T), sizeof(T));
      hu[i] = static_cast<float>(value);
    }
  };
  if (type == "MET_SHORT")
    convert(std::int16_t{});
  else if (type == "MET_USHORT")
    convert(std::uint16_t{});
  else if (type == "MET_CHAR")
    convert(std::int8_t{});
  else if (type == "MET_UCHAR")
    convert(std::uint8_t{});
  else if (type == "MET_INT")
    convert(std::int32_t{});
  else if (type == "MET_UINT")
    convert(std::uint32_t{});
  else if (type == "MET_FLOAT")
    convert(float{});
  else
    convert(double{});
  for (float x : hu) {
    if (!std::isfinite(x)) return Fail(name + ": voxel values contain NaN or infinity");
  }
  return Volume(dims, spacing, direction, origin, std::move(hu), name + " (MetaImage)");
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
