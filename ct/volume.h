// A CT volume in Hounsfield units with its voxel grid placed in DICOM patient
// coordinates (LPS, mm).
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <string>
#include <vector>

namespace station::ct {

// Voxel (i, j, k) has its centre at
//   x_in_patient = origin_mm + direction * diag(spacing_mm) * (i, j, k)^T
// where the columns of `direction` are the unit LPS directions of the i, j, k
// axes (DICOM ImageOrientationPatient and the slice normal). Voxels are
// stored with i fastest: index = i + nx * (j + ny * k). Anisotropic spacing is
// kept as loaded; the renderer works through index_from_patient().
//
// A Volume is immutable after construction; copies share nothing mutable, so
// it may be read from any number of threads. Each constructed volume gets a
// process-unique serial() that renderers use to cache derived data.
class Volume {
 public:
  // Preconditions (STATION_CHECK): dims > 0, spacing > 0, direction
  // invertible, hu.size() == nx * ny * nz. Loaders validate before calling.
  Volume(Eigen::Vector3i dims, Eigen::Vector3d spacing_mm, Eigen::Matrix3d direction,
         Eigen::Vector3d origin_mm, std::vector<float> hu, std::string source);

  const Eigen::Vector3i& dims() const { return dims_; }
  const Eigen::Vector3d& spacing_mm() const { return spacing_mm_; }
  const Eigen::Matrix3d& direction() const { return direction_; }
  const Eigen::Vector3d& origin_mm() const { return origin_mm_; }
  const std::vector<float>& hu() const { return hu_; }
  // Where the volume came from (file name and format), for logs and `info`.
  const std::string& source() const { return source_; }
  std::uint64_t serial() const { return serial_; }

  std::int64_t VoxelCount() const { return std::int64_t{dims_.x()} * dims_.y() * dims_.z(); }
  float At(int i, int j, int k) const {
    return hu_[static_cast<std::size_t>(i + dims_.x() * (j + std::int64_t{dims_.y()} * k))];
  }

  // Affine maps between voxel index (i, j, k) and patient LPS mm.
  Eigen::Affine3d PatientFromIndex() const;
  Eigen::Affine3d IndexFromPatient() const;
  // Patient position of the centre of the voxel grid (the default isocentre).
  Eigen::Vector3d CentreMm() const;
  // Smallest and largest HU value.
  std::pair<float, float> HuRange() const;
  // Three-letter orientation code of the i, j, k axes, each the patient
  // direction the axis points towards most (e.g. "LPS", "RAS", "LPI").
  std::string OrientationCode() const;

 private:
  Eigen::Vector3i dims_;
  Eigen::Vector3d spacing_mm_;
  Eigen::Matrix3d direction_;
  Eigen::Vector3d origin_mm_;
  std::vector<float> hu_;
  std::string source_;
  std::uint64_t serial_;
};

}  // namespace station::ct
