// Volume: grid geometry helpers.
#include "ct/volume.h"

#include <algorithm>
#include <atomic>
#include <cmath>

#include "core/check.h"

namespace station::ct {
namespace {

std::uint64_t NextSerial() {
  static std::atomic<std::uint64_t> counter{1};
  return counter.fetch_add(1, std::memory_order_relaxed);
}

}  // namespace

Volume::Volume(Eigen::Vector3i dims, Eigen::Vector3d spacing_mm, Eigen::Matrix3d direction,
               Eigen::Vector3d origin_mm, std::vector<float> hu, std::string source)
    : dims_(std::move(dims)),
      spacing_mm_(std::move(spacing_mm)),
      direction_(std::move(direction)),
      origin_mm_(std::move(origin_mm)),
      hu_(std::move(hu)),
      source_(std::move(source)),
      serial_(NextSerial()) {
  STATION_CHECK(dims_.minCoeff() > 0, "Volume: dimensions must be positive");
  STATION_CHECK(spacing_mm_.minCoeff() > 0 && spacing_mm_.allFinite(),
                "Volume: spacing must be positive");
  STATION_CHECK(std::abs(direction_.determinant()) > 1e-6, "Volume: direction not invertible");
  STATION_CHECK(static_cast<std::int64_t>(hu_.size()) == VoxelCount(),
                "Volume: voxel count does not match dimensions");
}

Eigen::Affine3d Volume::PatientFromIndex() const {
  Eigen::Affine3d a = Eigen::Affine3d::Identity();
  a.linear() = direction_ * spacing_mm_.asDiagonal();
  a.translation() = origin_mm_;
  return a;
}

Eigen::Affine3d Volume::IndexFromPatient() const { return PatientFromIndex().inverse(); }

Eigen::Vector3d Volume::CentreMm() const {
  return PatientFromIndex() * (0.5 * (dims_.cast<double>() - Eigen::Vector3d::Ones()));
}

std::pair<float, float> Volume::HuRange() const {
  // A plain min/max loop: std::minmax_element keeps positions and branches
  // per voxel, ~5x slower on a 7 M voxel head CT (most of `station-ct info`
  // after the load).
  float lo = hu_.front();
  float hi = hu_.front();
  for (const float v : hu_) {
    lo = std::min(lo, v);
    hi = std::max(hi, v);
  }
  return {lo, hi};
}

std::string Volume::OrientationCode() const {
  // LPS: +x = Left, +y = Posterior, +z = Superior.
  static constexpr char kPositive[3] = {'L', 'P', 'S'};
  static constexpr char kNegative[3] = {'R', 'A', 'I'};
  std::string code;
  for (int axis = 0; axis < 3; ++axis) {
    Eigen::Index best = 0;
    direction_.col(axis).cwiseAbs().maxCoeff(&best);
    code += direction_(best, axis) >= 0 ? kPositive[best] : kNegative[best];
  }
  return code;
}

}  // namespace station::ct
