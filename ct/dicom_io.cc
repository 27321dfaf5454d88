// DICOM CT series assembly (GDCM): geometry from ImagePositionPatient and
// ImageOrientationPatient (DICOM PS3.3 C.7.6.2), HU from each slice's rescale.
#include "ct/dicom_io.h"

#include <gdcmAttribute.h>
#include <gdcmImageReader.h>
#include <gdcmImageWriter.h>
#include <gdcmReader.h>
#include <gdcmStringFilter.h>
#include <gdcmTrace.h>
#include <gdcmUIDGenerator.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstring>
#include <fstream>
#include <optional>
#include <sstream>
#include <thread>

#include "ct/dicom_meta_check.h"

namespace station::ct {

namespace fs = std::filesystem;
using core::Fail;

namespace {

const gdcm::Tag kModality(0x0008, 0x0060);
const gdcm::Tag kSeriesUid(0x0020, 0x000e);
const gdcm::Tag kInstanceNumber(0x0020, 0x0013);
const gdcm::Tag kPosition(0x0020, 0x0032);
const gdcm::Tag kOrientation(0x0020, 0x0037);
const gdcm::Tag kPixelSpacing(0x0028, 0x0030);
const gdcm::Tag kRows(0x0028, 0x0010);
const gdcm::Tag kColumns(0x0028, 0x0011);
const gdcm::Tag kSlope(0x0028, 0x1053);
const gdcm::Tag kIntercept(0x0028, 0x1052);
const gdcm::Tag kSliceThickness(0x0018, 0x0050);
const gdcm::Tag kGantryTilt(0x0018, 0x1120);
const gdcm::Tag kPixelData(0x7fe0, 0x0010);
const gdcm::Tag kNumberOfFrames(0x0028, 0x0008);

std::string Trim(std::string s) {
  const auto b = s.find_first_not_of(" \t\r\n");
  const auto e = s.find_last_not_of(std::string(" \t\r\n\0", 5));
  return b == std::string::npos ? std::string() : s.substr(b, e - b + 1);
}

// Parses a DICOM multi-valued decimal string ("a\b\c").
std::vector<double> ParseDecimals(const std::string& text) {
  std::string spaced = text;
  std::replace(spaced.begin(), spaced.end(), '\\', ' ');
  std::istringstream in(spaced);
  std::vector<double> out;
  double v = 0;
  while (in >> v) out.push_back(v);
  return out;
}

bool HasDicmSignature(const fs::path& file) {
  std::ifstream in(file, std::ios::binary);
  char buffer[132] = {};
  in.read(buffer, sizeof(buffer));
  return in.gcount() == 132 && std::memcmp(buffer + 128, "DICM", 4) == 0;
}

// CheckFileMetaGroup on the file's first bytes: GDCM aborts on some
// malformed meta groups instead of failing, so it never sees one.
core::Status CheckMetaGroupOf(const fs::path& file) {
  std::error_code ec;
  const std::uint64_t size = fs::file_size(file, ec);
  if (ec) return Fail(file.string() + ": cannot read: " + ec.message());
  std::ifstream in(file, std::ios::binary);
  std::string head(static_cast<std::size_t>(std::min<std::uint64_t>(size, kFileMetaHeadBytes)),
                   '\0');
  in.read(head.data(), static_cast<std::streamsize>(head.size()));
  if (!in) return Fail(file.string() + ": cannot read its first bytes");
  const core::Status meta = CheckFileMetaGroup(head, size);
  if (!meta.ok()) return Fail(file.string() + ": " + meta.error().message);
  return core::OkStatus();
}

// True when the native (uncompressed) PixelData element of `file` declares
// more bytes than the file holds. GDCM reads such files without complaint and
// pads the value, so the element header is located here: tag (7FE0,0010)
// little endian, then either explicit VR OB/OW, 2 reserved bytes and a 32-bit
// length (PS3.5 7.1.2) or, implicit VR, the 32-bit length directly.
bool PixelDataTruncated(const fs::path& file, std::size_t expected) {
  std::ifstream in(file, std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  static const std::string kTag("\xe0\x7f\x10\x00", 4);
  auto u32 = [&](std::size_t at) {
    std::uint32_t v = 0;
    std::memcpy(&v, bytes.data() + at, 4);
    return v;
  };
  for (std::size_t at = bytes.find(kTag); at != std::string::npos; at = bytes.find(kTag, at + 1)) {
    if (at + 12 > bytes.size()) return true;
    const std::string vr = bytes.substr(at + 4, 2);
    std::size_t start = 0;
    std::uint32_t length = 0;
    if ((vr == "OW" || vr == "OB") && bytes[at + 6] == 0 && bytes[at + 7] == 0) {
      length = u32(at + 8);
      start = at + 12;
    } else if (u32(at + 4) == expected) {
      length = u32(at + 4);
      start = at + 8;
    } else {
      continue;  // the byte pattern inside some other value
    }
    if (length == 0xffffffffu) return false;  // encapsulated: the codec checks
    return start + length > bytes.size();
  }
  return false;
}

// Pixels of a decoded single-frame monochrome image as raw stored values
// (sign-extended from BitsStored), before the modality rescale.
core::Status DecodePixels(const gdcm::Image& image, const std::string& name, DicomSlice* slice) {
  const gdcm::PixelFormat& pf = image.GetPixelFormat();
  if (pf.GetSamplesPerPixel() != 1) return Fail(name + ": colour image, not a CT slice");
  const std::size_t n = static_cast<std::size_t>(slice->rows) * slice->cols;
  const unsigned long length = image.GetBufferLength();
  const unsigned bits_allocated = pf.GetBitsAllocated();
  const unsigned bits_stored = std::clamp<unsigned>(pf.GetBitsStored(), 1, bits_allocated);
  const bool is_signed = pf.GetPixelRepresentation() == 1;
  if (bits_allocated != 8 && bits_allocated != 16 && bits_allocated != 32) {
    return Fail(name + ": unsupported BitsAllocated " + std::to_string(bits_allocated));
  }
  if (length != n * (bits_allocated / 8)) {
    return Fail(name + ": pixel data size does not match Rows x Columns (truncated?)");
  }
  std::vector<char> buffer(length);
  if (!image.GetBuffer(buffer.data())) {
    return Fail(name + ": cannot decode pixel data (truncated or unsupported compression)");
  }
  slice->hu.resize(n);
  const int shift = static_cast<int>(32 - bits_stored);
  for (std::size_t i = 0; i < n; ++i) {
    std::uint32_t raw = 0;
    if (bits_allocated == 8) {
      raw = static_cast<std::uint8_t>(buffer[i]);
    } else if (bits_allocated == 16) {
      std::uint16_t v;
      std::memcpy(&v, buffer.data() + 2 * i, 2);
      raw = v;
    } else {
      std::memcpy(&raw, buffer.data() + 4 * i, 4);
    }
    // Keep the low BitsStored bits, sign-extending when signed (PS3.5 8.1.1).
    double value;
    if (is_signed) {
      value = static_cast<double>(static_cast<std::int32_t>(raw << shift) >> shift);
    } else {
      value = static_cast<double>(shift > 0 ? (raw << shift) >> shift : raw);
    }
    slice->hu[i] = static_cast<float>(value * slice->slope + slice->intercept);
  }
  return core::OkStatus();
}

core::Status ParseHeader(const gdcm::File& file, const std::string& name, DicomSlice* s) {
  gdcm::StringFilter sf;
  sf.SetFile(file);
  const gdcm::DataSet& ds = file.GetDataSet();
  auto get = [&](const gdcm::Tag& tag) {
    return ds.FindDataElement(tag) ? Trim(sf.ToString(tag)) : std::string();
  };
  s->modality = get(kModality);
  s->series_uid = get(kSeriesUid);
  const std::string frames = get(kNumberOfFrames);
  if (!frames.empty() && std::atoi(frames.c_str()) > 1) {
    return Fail(name + ": multi-frame image (" + frames + " frames); expected one slice per file");
  }
  s->rows = std::atoi(get(kRows).c_str());
  s->cols = std::atoi(get(kColumns).c_str());
  if (s->rows <= 0 || s->cols <= 0 || s->rows > 8192 || s->cols > 8192) {
    return Fail(name + ": missing or bad Rows/Columns");
  }
  const auto ipp = ParseDecimals(get(kPosition));
  if (ipp.size() != 3) return Fail(name + ": no ImagePositionPatient (0020,0032)");
  s->position_mm << ipp[0], ipp[1], ipp[2];
  const auto iop = ParseDecimals(get(kOrientation));
  if (iop.size() != 6) return Fail(name + ": no ImageOrientationPatient (0020,0037)");
  s->row_dir << iop[0], iop[1], iop[2];
  s->col_dir << iop[3], iop[4], iop[5];
  if (std::abs(s->row_dir.norm() - 1) > 1e-2 || std::abs(s->col_dir.norm() - 1) > 1e-2 ||
      std::abs(s->row_dir.dot(s->col_dir)) > 1e-2) {
    return Fail(name + ": ImageOrientationPatient is not two orthogonal unit vectors");
  }
  s->row_dir.normalize();
  s->col_dir.normalize();
  const auto ps = ParseDecimals(get(kPixelSpacing));
  if (ps.size() != 2 || !(ps[0] > 0) || !(ps[1] > 0)) {
    return Fail(name + ": no valid PixelSpacing (0028,0030)");
  }
  s->spacing_j_mm = ps[0];
  s->spacing_i_mm = ps[1];
  const auto slope = ParseDecimals(get(kSlope));
  const auto intercept = ParseDecimals(get(kIntercept));
  s->slope = slope.empty() ? 1.0 : slope[0];
  s->intercept = intercept.empty() ? 0.0 : intercept[0];
  if (!std::isfinite(s->slope) || s->slope == 0 || !std::isfinite(s->intercept)) {
    return Fail(name + ": bad RescaleSlope/RescaleIntercept");
  }
  const auto thickness = ParseDecimals(get(kSliceThickness));
  s->slice_thickness_mm = thickness.empty() ? 0.0 : thickness[0];
  const auto tilt = ParseDecimals(get(kGantryTilt));
  s->gantry_tilt_deg = tilt.empty() ? 0.0 : tilt[0];
  s->instance_number = std::atoi(get(kInstanceNumber).c_str());
  return core::OkStatus();
}

std::string Mm(double v) {
  std::ostringstream out;
  out.precision(4);
  out << v;
  return out.str();
}

}  // namespace

core::Result<DicomSlice> ReadDicomSlice(const fs::path& file, bool read_pixels) {
  const std::string name = file.string();
  std::error_code ec;
  if (!fs::is_regular_file(file, ec)) return Fail(name + ": no such file");
  // GDCM prints its warnings on std::cerr; our errors say what matters.
  static const bool quiet = [] {
    gdcm::Trace::WarningOff();
    gdcm::Trace::DebugOff();
    return true;
  }();
  (void)quiet;
  STATION_RETURN_IF_ERROR(CheckMetaGroupOf(file));
  DicomSlice slice;
  slice.file = file;
  if (read_pixels) {
    gdcm::ImageReader reader;
    reader.SetFileName(name.c_str());
    if (!reader.Read()) {
      return Fail(name + ": cannot read as a DICOM image (truncated, corrupt or no pixel data)");
    }
    STATION_RETURN_IF_ERROR(ParseHeader(reader.GetFile(), name, &slice));
    // GDCM accepts a file cut inside uncompressed pixel data and hands back
    // the short value, so compare its length with what the header promises.
    const gdcm::DataSet& ds = reader.GetFile().GetDataSet();
    if (!ds.FindDataElement(kPixelData)) return Fail(name + ": no pixel data");
    const gdcm::ByteValue* stored = ds.GetDataElement(kPixelData).GetByteValue();
    const gdcm::Image& image = reader.GetImage();
    if (stored != nullptr) {
      const std::size_t expected = static_cast<std::size_t>(slice.rows) * slice.cols *
                                   ((image.GetPixelFormat().GetBitsAllocated() + 7) / 8) *
                                   image.GetPixelFormat().GetSamplesPerPixel();
      if (stored->GetLength() < expected || PixelDataTruncated(file, expected)) {
        return Fail(name + ": truncated pixel data (file ends before the " +
                    std::to_string(expected) + " bytes of pixels)");
      }
    }
    if (static_cast<int>(image.GetDimension(0)) != slice.cols ||
        static_cast<int>(image.GetDimension(1)) != slice.rows) {
      return Fail(name + ": pixel data dimensions disagree with Rows/Columns");
    }
    STATION_RETURN_IF_ERROR(DecodePixels(image, name, &slice));
  } else {
    gdcm::Reader reader;
    reader.SetFileName(name.c_str());
    if (!reader.ReadUpToTag(kPixelData)) return Fail(name + ": cannot read as DICOM");
    STATION_RETURN_IF_ERROR(ParseHeader(reader.GetFile(), name, &slice));
  }
  return slice;
}

namespace {

// The folder's files, sorted, without hidden files and DICOMDIR.
core::Result<std::vector<fs::path>> ListSeriesFiles(const fs::path& folder) {
  const std::string name = folder.string();
  std::error_code ec;
  if (!fs::is_directory(folder, ec)) return Fail(name + ": not a folder");
  std::vector<fs::path> files;
  for (const auto& entry : fs::directory_iterator(folder, ec)) {
    const std::string base = entry.path().filename().string();
    if (!entry.is_regular_file() || base.empty() || base[0] == '.' || base == "DICOMDIR") continue;
    files.push_back(entry.path());
  }
  if (ec) return Fail(name + ": cannot list folder: " + ec.message());
  std::sort(files.begin(), files.end());
  spdlog::debug("ct: reading {} files from {}", files.size(), name);
  return files;
}

// ReadDicomSlice (with pixels) of every file, spread over the hardware
// threads: decoding (JPEG 2000 slices above all) dominates a series' load,
// and each file is independent. Results are in the order of `files`.
std::vector<core::Result<DicomSlice>> ReadSlicesInParallel(const std::vector<fs::path>& files) {
  std::vector<std::optional<core::Result<DicomSlice>>> read(files.size());
  std::atomic<std::size_t> next{0};
  auto worker = [&] {
    for (std::size_t i = next.fetch_add(1); i < files.size(); i = next.fetch_add(1))
      read[i].emplace(ReadDicomSlice(files[i], /*read_pixels=*/true));
  };
  const std::size_t threads =
      std::min<std::size_t>(files.size(), std::max(1u, std::thread::hardware_concurrency()));
  std::vector<std::thread> pool;
  for (std::size_t t = 1; t < threads; ++t) pool.emplace_back(worker);
  worker();
  for (auto& thread : pool) thread.join();
  std::vector<core::Result<DicomSlice>> out;
  out.reserve(files.size());
  for (auto& r : read) out.push_back(std::move(*r));
  return out;
}

// Every CT slice of the files with their pixels.
core::Result<std::vector<DicomSlice>> ReadCtSlices(const std::vector<fs::path>& files,
                                                   const std::string& name) {
  std::vector<core::Result<DicomSlice>> read = ReadSlicesInParallel(files);
  std::vector<DicomSlice> slices;
  for (std::size_t i = 0; i < files.size(); ++i) {
    const fs::path& file = files[i];
    auto& slice = read[i];
    if (!slice.ok()) {
      // A file that is not DICOM at all (a README, a JSON) is not our
      // business; a DICOM file that fails to read is an error.
      // (The probe only runs on files whose meta group passed the check.)
      if (!HasDicmSignature(file) && CheckMetaGroupOf(file).ok()) {
        gdcm::Reader probe;
        probe.SetFileName(file.string().c_str());
        if (!probe.Read()) continue;
      }
      return slice.error();
    }
    if (slice->modality != "CT") {
      return Fail(file.string() + ": modality is '" + slice->modality +
                  "', not CT; the station renders CT series only");
    }
    slices.push_back(std::move(slice).value());
  }
  if (slices.empty()) return Fail(name + ": no DICOM CT files in the folder");
  return slices;
}

// One series: one UID, image size, orientation and pixel spacing.
core::Status CheckOneSeries(const std::vector<DicomSlice>& slices, const std::string& name) {
  const DicomSlice& first = slices.front();
  for (const DicomSlice& s : slices) {
    if (s.series_uid != first.series_uid) {
      return Fail(name + ": files of more than one series (" + first.file.filename().string() +
                  " has SeriesInstanceUID '" + first.series_uid + "', " +
                  s.file.filename().string() + " '" + s.series_uid + "')");
    }
    if (s.rows != first.rows || s.cols != first.cols) {
      return Fail(name + ": mixed image sizes (" + s.file.filename().string() + ")");
    }
    if ((s.row_dir - first.row_dir).norm() > 1e-3 || (s.col_dir - first.col_dir).norm() > 1e-3) {
      return Fail(name + ": mixed ImageOrientationPatient (" + s.file.filename().string() +
                  "); more than one series?");
    }
    if (std::abs(s.spacing_i_mm - first.spacing_i_mm) > 1e-4 ||
        std::abs(s.spacing_j_mm - first.spacing_j_mm) > 1e-4) {
      return Fail(name + ": mixed PixelSpacing (" + s.file.filename().string() + ")");
    }
  }
  return core::OkStatus();
}

// The slice-to-slice step (mm, LPS) of slices sorted along `normal`: the
// slice thickness along the normal for one slice, else the mean step, after
// checking that the gaps are regular (no duplicates, none missing).
core::Result<Eigen::Vector3d> SliceStep(const std::vector<DicomSlice>& slices,
                                        const Eigen::Vector3d& normal, const std::string& name) {
  const std::size_t nz = slices.size();
  double dz = slices.front().slice_thickness_mm > 0 ? slices.front().slice_thickness_mm : 1.0;
  if (nz == 1) return Eigen::Vector3d(normal * dz);
  std::vector<double> gaps;
  for (std::size_t k = 1; k < nz; ++k) {
    const double gap = (slices[k].position_mm - slices[k - 1].position_mm).dot(normal);
    if (gap < 1e-3) {
      return Fail(name + ": duplicate slice position " + Mm(slices[k].position_mm.dot(normal)) +
                  " mm along the normal (" + slices[k - 1].file.filename().string() + " and " +
                  slices[k].file.filename().string() + ")");
    }
    gaps.push_back(gap);
  }
  std::vector<double> sorted = gaps;
  std::nth_element(sorted.begin(), sorted.begin() + static_cast<long>(sorted.size() / 2),
                   sorted.end());
  dz = sorted[sorted.size() / 2];
  for (std::size_t k = 0; k < gaps.size(); ++k) {
    if (gaps[k] > 1.5 * dz) {
      return Fail(name + ": missing slice(s) between " + slices[k].file.filename().string() +
                  " and " + slices[k + 1].file.filename().string() + " (gap " + Mm(gaps[k]) +
                  " mm, slice spacing " + Mm(dz) + " mm)");
    }
    if (std::abs(gaps[k] - dz) > 0.1 * dz) {
      return Fail(name + ": irregular slice spacing (" + Mm(gaps[k]) + " mm next to " +
                  slices[k].file.filename().string() + ", median " + Mm(dz) + " mm)");
    }
  }
  return Eigen::Vector3d((slices.back().position_mm - slices.front().position_mm) /
                         static_cast<double>(nz - 1));
}

// Bilinear sample of slice s at input pixel (x0 + fx, y0 + fy), edges clamped.
double SampleSlice(const DicomSlice& s, int x0, int y0, double fx, double fy) {
  auto at = [&](int xi, int yi) -> double {
    xi = std::clamp(xi, 0, s.cols - 1);
    yi = std::clamp(yi, 0, s.rows - 1);
    return s.hu[static_cast<std::size_t>(yi) * s.cols + xi];
  };
  return (1 - fy) * ((1 - fx) * at(x0, y0) + fx * at(x0 + 1, y0)) +
         fy * ((1 - fx) * at(x0, y0 + 1) + fx * at(x0 + 1, y0 + 1));
}

// A gantry-tilted stack (each slice shifted in its plane by k * (shift_i,
// shift_j) voxels) resampled onto an orthogonal grid that holds every slice.
Volume ResampleTilted(const std::vector<DicomSlice>& slices, double shift_i, double shift_j,
                      const Eigen::Vector3d& spacing, const Eigen::Matrix3d& direction,
                      const std::string& name, const std::string& source) {
  const DicomSlice& first = slices.front();
  const std::size_t nz = slices.size();
  const double total_i = shift_i * static_cast<double>(nz - 1);
  const double total_j = shift_j * static_cast<double>(nz - 1);
  spdlog::info(
      "ct: {} is gantry-tilted (in-plane shift {:.2f}, {:.2f} voxels over the stack); "
      "resampling onto an orthogonal grid",
      name, total_i, total_j);
  const int extra_i = static_cast<int>(std::ceil(std::abs(total_i) - 1e-6));
  const int extra_j = static_cast<int>(std::ceil(std::abs(total_j) - 1e-6));
  const int nx = first.cols + extra_i;
  const int ny = first.rows + extra_j;
  // The grid grows towards the side the stack drifts to.
  const double off_i = total_i < 0 ? -static_cast<double>(extra_i) : 0.0;
  const double off_j = total_j < 0 ? -static_cast<double>(extra_j) : 0.0;
  const Eigen::Vector3d origin = slices.front().position_mm +
                                 off_i * first.spacing_i_mm * first.row_dir +
                                 off_j * first.spacing_j_mm * first.col_dir;
  std::vector<float> hu(static_cast<std::size_t>(nx) * ny * nz, -1024.0f);
  for (std::size_t k = 0; k < nz; ++k) {
    const DicomSlice& s = slices[k];
    // Output voxel (i, j) of slice k sits at input index (i + off - k*shift).
    const double di = off_i - static_cast<double>(k) * shift_i;
    const double dj = off_j - static_cast<double>(k) * shift_j;
    for (int j = 0; j < ny; ++j) {
      const double y = j + dj;
      const int y0 = static_cast<int>(std::floor(y));
      const double fy = y - y0;
      for (int i = 0; i < nx; ++i) {
        const double x = i + di;
        const int x0 = static_cast<int>(std::floor(x));
        const double fx = x - x0;
        if (x0 < -1 || y0 < -1 || x0 >= s.cols || y0 >= s.rows) continue;
        hu[(k * ny + static_cast<std::size_t>(j)) * nx + i] =
            static_cast<float>(SampleSlice(s, x0, y0, fx, fy));
      }
    }
  }
  return Volume(Eigen::Vector3i(nx, ny, static_cast<int>(nz)), spacing, direction, origin,
                std::move(hu), source + ", tilt resampled");
}

}  // namespace

core::Result<Volume> LoadDicomSeries(const fs::path& folder) {
  const std::string name = folder.string();
  auto files = ListSeriesFiles(folder);
  if (!files.ok()) return files.error();
  auto read = ReadCtSlices(*files, name);
  if (!read.ok()) return read.error();
  std::vector<DicomSlice>& slices = *read;
  STATION_RETURN_IF_ERROR(CheckOneSeries(slices, name));
  // Sort along the slice normal n = row x col (PS3.3 C.7.6.2.1.1).
  const DicomSlice& first_read = slices.front();
  const Eigen::Vector3d normal = first_read.row_dir.cross(first_read.col_dir).normalized();
  std::sort(slices.begin(), slices.end(), [&](const DicomSlice& a, const DicomSlice& b) {
    return a.position_mm.dot(normal) < b.position_mm.dot(normal);
  });
  auto step = SliceStep(slices, normal, name);
  if (!step.ok()) return step.error();
  const DicomSlice& first = slices.front();
  const std::size_t nz = slices.size();
  // Tilt: the slice-to-slice step has an in-plane part (gantry tilt, PS3.3
  // C.8.2.1.1.1). Each slice is shifted in its plane by k * that part.
  const double shift_i = step->dot(first.row_dir) / first.spacing_i_mm;  // voxels per slice
  const double shift_j = step->dot(first.col_dir) / first.spacing_j_mm;
  const bool tilted = std::abs(shift_i) * static_cast<double>(nz - 1) > 0.01 ||
                      std::abs(shift_j) * static_cast<double>(nz - 1) > 0.01;
  const double spacing_k = step->dot(normal);

  Eigen::Matrix3d direction;
  direction << first.row_dir, first.col_dir, normal;
  const Eigen::Vector3d spacing(first.spacing_i_mm, first.spacing_j_mm, spacing_k);
  const std::string source = name + " (DICOM, " + std::to_string(nz) + " slices)";
  if (tilted) return ResampleTilted(slices, shift_i, shift_j, spacing, direction, name, source);
  std::vector<float> hu;
  hu.reserve(static_cast<std::size_t>(first.rows) * first.cols * nz);
  for (const DicomSlice& s : slices) hu.insert(hu.end(), s.hu.begin(), s.hu.end());
  return Volume(Eigen::Vector3i(first.cols, first.rows, static_cast<int>(nz)), spacing, direction,
                slices.front().position_mm, std::move(hu), source);
}

namespace {

// Replaces (or adds) attribute (G, E) of `ds` with `value`.
template <std::uint16_t G, std::uint16_t E, typename V>
void SetAttribute(gdcm::DataSet& ds, const V& value) {
  gdcm::Attribute<G, E> attribute;
  attribute.SetValue(value);
  ds.Replace(attribute.GetAsDataElement());
}

// The image module of one slice: size, geometry, rescale and the pixels
// stored as int16 (HU rescaled by the slice's slope and intercept).
void FillImage(const DicomSlice& slice, gdcm::Image& image) {
  const std::size_t n = static_cast<std::size_t>(slice.rows) * slice.cols;
  image.SetNumberOfDimensions(2);
  image.SetDimension(0, static_cast<unsigned>(slice.cols));
  image.SetDimension(1, static_cast<unsigned>(slice.rows));
  image.SetPixelFormat(gdcm::PixelFormat::INT16);
  image.SetPhotometricInterpretation(gdcm::PhotometricInterpretation::MONOCHROME2);
  image.SetSpacing(0, slice.spacing_i_mm);
  image.SetSpacing(1, slice.spacing_j_mm);
  // Per component: SetOrigin(const double*) of a 2D image keeps only x and y
  // (gdcmImage.cxx), and the slice position needs z.
  for (unsigned a = 0; a < 3; ++a) image.SetOrigin(a, slice.position_mm[a]);
  const double cosines[6] = {slice.row_dir.x(), slice.row_dir.y(), slice.row_dir.z(),
                             slice.col_dir.x(), slice.col_dir.y(), slice.col_dir.z()};
  image.SetDirectionCosines(cosines);
  image.SetSlope(slice.slope);
  image.SetIntercept(slice.intercept);
  std::vector<std::int16_t> stored(n);
  for (std::size_t i = 0; i < n; ++i) {
    const double v = std::round((slice.hu[i] - slice.intercept) / slice.slope);
    stored[i] = static_cast<std::int16_t>(std::clamp(v, -32768.0, 32767.0));
  }
  gdcm::DataElement pixels(kPixelData);
  pixels.SetByteValue(reinterpret_cast<const char*>(stored.data()),
                      static_cast<std::uint32_t>(n * sizeof(std::int16_t)));
  image.SetDataElement(pixels);
}

// SOP, study, series, patient and acquisition attributes of one CT slice.
void SetSliceAttributes(const DicomSlice& slice, const DicomWriteInfo& info, gdcm::DataSet& ds) {
  gdcm::UIDGenerator uid;
  SetAttribute<0x0008, 0x0016>(ds,
                               gdcm::MediaStorage::GetMSString(gdcm::MediaStorage::CTImageStorage));
  SetAttribute<0x0008, 0x0018>(ds, uid.Generate());
  SetAttribute<0x0008, 0x0060>(ds, info.modality);
  SetAttribute<0x0020, 0x000d>(
      ds, info.study_uid.empty() ? std::string(uid.Generate()) : info.study_uid);
  SetAttribute<0x0020, 0x000e>(
      ds, info.series_uid.empty() ? std::string(uid.Generate()) : info.series_uid);
  SetAttribute<0x0020, 0x0013>(ds, slice.instance_number);
  SetAttribute<0x0010, 0x0010>(ds, info.patient_name);
  SetAttribute<0x0008, 0x103e>(ds, info.series_description);
  if (slice.slice_thickness_mm > 0) SetAttribute<0x0018, 0x0050>(ds, slice.slice_thickness_mm);
  SetAttribute<0x0018, 0x1120>(ds, slice.gantry_tilt_deg);
}

}  // namespace

core::Status WriteDicomSlice(const DicomSlice& slice, const DicomWriteInfo& info,
                             const fs::path& file) {
  const std::size_t n = static_cast<std::size_t>(slice.rows) * slice.cols;
  if (slice.rows <= 0 || slice.cols <= 0 || slice.hu.size() != n) {
    return Fail(file.string() + ": slice pixels do not match rows x cols");
  }
  gdcm::ImageWriter writer;
  FillImage(slice, writer.GetImage());
  SetSliceAttributes(slice, info, writer.GetFile().GetDataSet());

  // Write beside and rename, so a reader never sees a partial file.
  const fs::path tmp = file.parent_path() / (std::string(".") + file.filename().string() + ".tmp");
  writer.SetFileName(tmp.string().c_str());
  if (!writer.Write()) return Fail(file.string() + ": GDCM could not write the file");
  std::error_code ec;
  fs::rename(tmp, file, ec);
  if (ec) return Fail(file.string() + ": " + ec.message());
  return core::OkStatus();
}

core::Status WriteDicomSeries(const Volume& volume, const fs::path& folder,
                              const DicomWriteInfo& info) {
  const Eigen::Matrix3d& r = volume.direction();
  if (!(r.transpose() * r).isIdentity(1e-6)) {
    return Fail(folder.string() + ": DICOM needs orthonormal volume axes");
  }
  std::error_code ec;
  fs::create_directories(folder, ec);
  if (ec) return Fail(folder.string() + ": cannot create folder: " + ec.message());
  DicomWriteInfo series_info = info;
  gdcm::UIDGenerator uid;
  if (series_info.series_uid.empty()) series_info.series_uid = uid.Generate();
  if (series_info.study_uid.empty()) series_info.study_uid = uid.Generate();
  const auto& d = volume.dims();
  const Eigen::Affine3d patient_from_index = volume.PatientFromIndex();
  for (int k = 0; k < d.z(); ++k) {
    DicomSlice slice;
    slice.rows = d.y();
    slice.cols = d.x();
    slice.position_mm = patient_from_index * Eigen::Vector3d(0, 0, k);
    slice.row_dir = r.col(0);
    slice.col_dir = r.col(1);
    slice.spacing_i_mm = volume.spacing_mm().x();
    slice.spacing_j_mm = volume.spacing_mm().y();
    slice.slice_thickness_mm = volume.spacing_mm().z();
    slice.intercept = -1024.0;
    slice.instance_number = k + 1;
    const auto begin = volume.hu().begin() + static_cast<long>(k) * d.x() * d.y();
    slice.hu.assign(begin, begin + static_cast<long>(d.x()) * d.y());
    char file_name[32];
    std::snprintf(file_name, sizeof(file_name), "slice_%04d.dcm", k);
    STATION_RETURN_IF_ERROR(WriteDicomSlice(slice, series_info, folder / file_name));
  }
  return core::OkStatus();
}

}  // namespace station::ct
