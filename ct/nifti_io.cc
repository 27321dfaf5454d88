// NIfTI reader (niftilib): RAS world of the sform/qform converted to LPS.
#include <nifti2_io.h>

#include <cmath>
#include <memory>

#include "ct/volume_io.h"

namespace station::ct {

namespace fs = std::filesystem;
using core::Fail;

core::Result<Volume> LoadNifti(const fs::path& path) {
  const std::string name = path.string();
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) return Fail(name + ": no such file");
  nifti_set_debug_level(0);
  std::unique_ptr<nifti_image, void (*)(nifti_image*)> nim(nifti_image_read(name.c_str(), 1),
                                                           nifti_image_free);
  if (!nim) return Fail(name + ": not a readable NIfTI file (bad header or truncated data)");
  if (nim->nx <= 0 || nim->ny <= 0 || nim->nz <= 0) return Fail(name + ": empty image");
  if (nim->nt > 1 || nim->nu > 1 || nim->nv > 1 || nim->nw > 1) {
    return Fail(name + ": a 4D or higher image; expected one 3D CT volume");
  }
  if (nim->nx > 4096 || nim->ny > 4096 || nim->nz > 8192) return Fail(name + ": absurd dimensions");
  if (nim->data == nullptr) return Fail(name + ": no voxel data");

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
  Eigen::Vector3d spacing = linear.colwise().norm();
  if (!linear.allFinite() || !origin.allFinite() || spacing.minCoeff() <= 1e-6) {
    return Fail(name + ": degenerate voxel-to-world transform (zero or NaN spacing)");
  }
  const Eigen::Matrix3d direction = linear * spacing.cwiseInverse().asDiagonal();

  double slope = nim->scl_slope;
  double inter = nim->scl_inter;
  if (!std::isfinite(slope) || slope == 0.0) {
    slope = 1.0;
    inter = 0.0;
  }
  if (!std::isfinite(inter)) inter = 0.0;

  const auto n = static_cast<std::size_t>(nim->nvox);
  std::vector<float> hu(n);
  auto convert = [&](const auto* src) {
    for (std::size_t i = 0; i < n; ++i) {
      hu[i] = static_cast<float>(static_cast<double>(src[i]) * slope + inter);
    }
  };
  switch (nim->datatype) {
    case NIFTI_TYPE_INT8:
      convert(static_cast<const std::int8_t*>(nim->data));
      break;
    case NIFTI_TYPE_UINT8:
      convert(static_cast<const std::uint8_t*>(nim->data));
      break;
    case NIFTI_TYPE_INT16:
      convert(static_cast<const std::int16_t*>(nim->data));
      break;
    case NIFTI_TYPE_UINT16:
      convert(static_cast<const std::uint16_t*>(nim->data));
      break;
    case NIFTI_TYPE_INT32:
      convert(static_cast<const std::int32_t*>(nim->data));
      break;
    case NIFTI_TYPE_UINT32:
      convert(static_cast<const std::uint32_t*>(nim->data));
      break;
    case NIFTI_TYPE_FLOAT32:
      convert(static_cast<const float*>(nim->data));
      break;
    case NIFTI_TYPE_FLOAT64:
      convert(static_cast<const double*>(nim->data));
      break;
    default:
      return Fail(name + ": unsupported NIfTI datatype " + std::to_string(nim->datatype) +
                  " (expected a scalar integer or float type)");
  }
  for (float v : hu) {
    if (!std::isfinite(v)) return Fail(name + ": voxel values contain NaN or infinity");
  }
  return Volume(Eigen::Vector3i(static_cast<int>(nim->nx), static_cast<int>(nim->ny),
                                static_cast<int>(nim->nz)),
                spacing, direction, origin, std::move(hu), name + " (NIfTI)");
}

}  // namespace station::ct
