// NRRD reader (teem): space directions converted to DICOM LPS.
#include <teem/nrrd.h>

#include <cmath>
#include <cstdlib>
#include <memory>

#include "ct/internal/loader_checks.h"
#include "ct/volume_io.h"

namespace station::ct {

namespace fs = std::filesystem;
using core::Fail;

core::Result<Volume> LoadNrrd(const fs::path& path) {
  const std::string name = path.string();
  STATION_RETURN_IF_ERROR(internal::RequireRegularFile(path));
  std::unique_ptr<Nrrd, Nrrd* (*)(Nrrd*)> nrrd(nrrdNew(), nrrdNuke);
  if (nrrdLoad(nrrd.get(), name.c_str(), nullptr) != 0) {
    char* err = biffGetDone(NRRD);
    std::string message = err != nullptr ? err : "unknown error";
    std::free(err);
    while (!message.empty() && (message.back() == '\n' || message.back() == ' ')) {
      message.pop_back();
    }
    // teem's message spans lines; keep the first, most specific one.
    const auto newline = message.find('\n');
    if (newline != std::string::npos) message.resize(newline);
    return Fail(name + ": not a readable NRRD file: " + message);
  }
  if (nrrd->dim != 3) {
    return Fail(name + ": NRRD has " + std::to_string(nrrd->dim) +
                " axes; expected a 3D scalar volume");
  }
  Eigen::Vector3i dims;
  for (int a = 0; a < 3; ++a) {
    const std::size_t size = nrrd->axis[a].size;
    if (size == 0 || size > 8192) return Fail(name + ": bad axis size");
    dims[a] = static_cast<int>(size);
  }
  Eigen::Matrix3d linear = Eigen::Matrix3d::Identity();
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();
  if (nrrd->spaceDim == 3) {
    Eigen::Vector3d sign = Eigen::Vector3d::Ones();
    switch (nrrd->space) {
      case nrrdSpaceRightAnteriorSuperior:
        sign << -1, -1, 1;
        break;
      case nrrdSpaceLeftAnteriorSuperior:
        sign << 1, -1, 1;
        break;
      case nrrdSpaceLeftPosteriorSuperior:
      case nrrdSpaceScannerXYZ:
      case nrrdSpace3DRightHanded:
        break;
      default:
        return Fail(name + ": unsupported NRRD space (expected RAS, LAS or LPS)");
    }
    for (int a = 0; a < 3; ++a) {
      for (int r = 0; r < 3; ++r) linear(r, a) = sign[r] * nrrd->axis[a].spaceDirection[r];
      origin[a] = std::isfinite(nrrd->spaceOrigin[a]) ? sign[a] * nrrd->spaceOrigin[a] : 0.0;
    }
  } else {
    for (int a = 0; a < 3; ++a) {
      const double s = nrrd->axis[a].spacing;
      linear(a, a) = std::isfinite(s) && s > 0 ? s : 1.0;
    }
  }
  auto axes = internal::SplitAxes(linear, name, "degenerate space directions");
  if (!axes.ok()) return axes.error();
  const auto& [spacing, direction] = *axes;
  if (std::abs(direction.determinant()) < 1e-6)
    return Fail(name + ": space directions are collinear");
  if (nrrd->type <= nrrdTypeUnknown || nrrd->type >= nrrdTypeBlock) {
    return Fail(name + ": unsupported NRRD voxel type");
  }
  const std::size_t n = std::size_t(dims.x()) * dims.y() * dims.z();
  std::vector<float> hu(n);
  for (std::size_t i = 0; i < n; ++i) {
    const double v = nrrdDLookup[nrrd->type](nrrd->data, i);
    if (!std::isfinite(v)) return Fail(name + ": voxel values contain NaN or infinity");
    hu[i] = static_cast<float>(v);
  }
  return Volume(dims, spacing, direction, origin, std::move(hu), name + " (NRRD)");
}

}  // namespace station::ct
