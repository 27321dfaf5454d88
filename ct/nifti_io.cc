// NIfTI reader (niftilib): RAS world of the sform/qform converted to LPS.
#include <nifti2_io.h>

#include <cmath>
#include <memory>

#include "ct/internal/loader_checks.h"
#include "ct/volume_io.h"

namespace station::ct {

namespace fs = std::filesystem;
using core::Fail;

namespace {

// The voxels as float; without a rescale converted in one pass (no
// zero-filled vector first, not through double).
template <typename T>
std::vector<float> Rescale(const void* data, std::size_t n, double slope, double inter) {
  const T* src = static_cast<const T*>(data);
  if (slope == 1.0 && inter == 0.0) return std::vector<float>(src, src + n);
  std::vector<float> hu(n);
  for (std::size_t i = 0; i < n; ++i) {
    hu[i] = static_cast<float>(static_cast<double>(src[i]) * slope + inter);
  }
  return hu;
}

using Converter = std::vector<float> (*)(const void* data, std::size_t n, double slope,
                                         double inter);

// The scalar datatypes read, each with its converter.
struct Datatype {
  int code;
  Converter convert;
};

constexpr Datatype kDatatypes[] = {
    {NIFTI_TYPE_INT8, &Rescale<std::int8_t>},   {NIFTI_TYPE_UINT8, &Rescale<std::uint8_t>},
    {NIFTI_TYPE_INT16, &Rescale<std::int16_t>}, {NIFTI_TYPE_UINT16, &Rescale<std::uint16_t>},
    {NIFTI_TYPE_INT32, &Rescale<std::int32_t>}, {NIFTI_TYPE_UINT32, &Rescale<std::uint32_t>},
    {NIFTI_TYPE_FLOAT32, &Rescale<float>},      {NIFTI_TYPE_FLOAT64, &Rescale<double>}};

// The voxels as float, rescaled by scl_slope and scl_inter when set.
core::Result<std::vector<float>> ConvertVoxels(const nifti_image& nim, const std::string& name) {
  double slope = nim.scl_slope;
  double inter = nim.scl_inter;
  if (!std::isfinite(slope) || slope == 0.0) {
    slope = 1.0;
    inter = 0.0;
  }
  if (!std::isfinite(inter)) inter = 0.0;
  for (const Datatype& type : kDatatypes) {
    if (type.code != nim.datatype) continue;
    return type.convert(nim.data, static_cast<std::size_t>(nim.nvox), slope, inter);
  }
  return Fail(name + ": unsupported NIfTI datatype " + std::to_string(nim.datatype) +
              " (expected a scalar integer or float type)");
}

// Whether the data file can hold what the header claims: niftilib
// allocates the claimed size before reading, so without this a 352-byte
// file could make it allocate gigabytes (found by fuzz/volume_nii). Deflate
// cannot exceed 1032:1, which bounds a .gz.
core::Status CheckDataSize(const nifti_image& nim, const std::string& name) {
  std::error_code ec;
  const std::string data_file = nim.iname != nullptr ? nim.iname : name;
  const std::uintmax_t size = fs::file_size(data_file, ec);
  if (ec) return Fail(name + ": cannot read its voxel data file " + data_file);
  const bool gz = data_file.size() > 3 && data_file.compare(data_file.size() - 3, 3, ".gz") == 0;
  const std::uintmax_t offset = nim.iname_offset > 0 ? std::uintmax_t(nim.iname_offset) : 0;
  const std::uintmax_t available = gz ? size * 1032 : (size > offset ? size - offset : 0);
  const std::uintmax_t needed = std::uintmax_t(nim.nvox) * std::uintmax_t(nim.nbyper);
  if (nim.nvox < 0 || nim.nbyper <= 0 || needed > available) {
    return Fail(name + ": truncated voxel data (the header claims " + std::to_string(needed) +
                " bytes)");
  }
  return core::OkStatus();
}

}  // namespace

core::Result<Volume> LoadNifti(const fs::path& path) {
  const std::string name = path.string();
  STATION_RETURN_IF_ERROR(internal::RequireRegularFile(path));
  nifti_set_debug_level(0);
  // The header first; the voxels once it has been checked.
  std::unique_ptr<nifti_image, void (*)(nifti_image*)> nim(nifti_image_read(name.c_str(), 0),
                                                           nifti_image_free);
  if (!nim) return Fail(name + ": not a readable NIfTI file (bad header or truncated data)");
  if (nim->nx <= 0 || nim->ny <= 0 || nim->nz <= 0) return Fail(name + ": empty image");
  if (nim->nt > 1 || nim->nu > 1 || nim->nv > 1 || nim->nw > 1) {
    return Fail(name + ": a 4D or higher image; expected one 3D CT volume");
  }
  if (nim->nx > 4096 || nim->ny > 4096 || nim->nz > 8192) return Fail(name + ": absurd dimensions");
  STATION_RETURN_IF_ERROR(CheckDataSize(*nim, name));
  if (nifti_image_load(nim.get()) != 0 || nim->data == nullptr)
    return Fail(name + ": not a readable NIfTI file (bad header or truncated data)");

  // Voxel index -> RAS mm (NIfTI-1 standard, nifti1.h "METHOD 3"/"METHOD 2").
  Eigen::Matrix4d ras_from_index = Eigen::Matrix4d::Identity();
  if (nim->sform_code > 0 || nim->qform_code > 0) {
    const nifti_dmat44& m = nim->sform_code > 0 ? nim->sto_xyz : nim->qto_xyz;
    for (int r = 0; r < 4; ++r) {
      for (int c = 0; c < 4; ++c) ras_from_index(r, c) = m.m[r][c];
    }
  } else {
    ras_from_index.diagonal().head<3>() << nim->dx, nim->dy, nim->dz;  // "METHOD 1"
  }
  // RAS -> LPS: x and y change sign.
  const Eigen::Matrix3d lps_from_ras = Eigen::Vector3d(-1, -1, 1).asDiagonal();
  const Eigen::Matrix3d linear = lps_from_ras * ras_from_index.topLeftCorner<3, 3>();
  const Eigen::Vector3d origin = lps_from_ras * ras_from_index.topRightCorner<3, 1>();
  const std::string degenerate = "degenerate voxel-to-world transform (zero or NaN spacing)";
  if (!origin.allFinite()) return Fail(name + ": " + degenerate);
  auto axes = internal::SplitAxes(linear, name, degenerate);
  if (!axes.ok()) return axes.error();
  auto hu = ConvertVoxels(*nim, name);
  if (!hu.ok()) return hu.error();
  STATION_RETURN_IF_ERROR(internal::RequireFinite(*hu, name));
  return Volume(Eigen::Vector3i(static_cast<int>(nim->nx), static_cast<int>(nim->ny),
                                static_cast<int>(nim->nz)),
                axes->spacing, axes->direction, origin, std::move(hu).value(), name + " (NIfTI)");
}

}  // namespace station::ct
