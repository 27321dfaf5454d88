// Checks the volume readers share, with their one-line errors.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include "core/result.h"

namespace station::ct::internal {

// "NAME: no such file" unless `path` is a regular file.
inline core::Status RequireRegularFile(const std::filesystem::path& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec))
    return core::Fail(path.string() + ": no such file");
  return core::OkStatus();
}

// "NAME: voxel values contain NaN or infinity" when one does.
inline core::Status RequireFinite(const std::vector<float>& hu, const std::string& name) {
  for (float v : hu) {
    if (!std::isfinite(v)) return core::Fail(name + ": voxel values contain NaN or infinity");
  }
  return core::OkStatus();
}

// An index-to-LPS linear map split into voxel spacing (its column norms)
// and direction (unit columns).
struct Axes {
  Eigen::Vector3d spacing;
  Eigen::Matrix3d direction;
};

// Fails with "NAME: <degenerate>" when `linear` has a non-finite entry, a
// spacing of at most 1e-6 mm or (nearly) parallel axes: Volume requires an
// invertible direction, and a NIfTI sform with two parallel axes reached it
// (found by fuzz/volume_nii).
inline core::Result<Axes> SplitAxes(const Eigen::Matrix3d& linear, const std::string& name,
                                    const std::string& degenerate) {
  const Eigen::Vector3d spacing = linear.colwise().norm();
  if (!linear.allFinite() || spacing.minCoeff() <= 1e-6)
    return core::Fail(name + ": " + degenerate);
  const Eigen::Matrix3d direction = linear * spacing.cwiseInverse().asDiagonal();
  if (!(std::abs(direction.determinant()) >= 1e-6)) return core::Fail(name + ": " + degenerate);
  return Axes{spacing, direction};
}

}  // namespace station::ct::internal
