// Rigid transform helpers.
#include "core/rigid_transform.h"

#include <algorithm>
#include <cmath>

namespace station::core {

double RotationAngleDeg(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  const double cos_angle = std::clamp(((a.transpose() * b).trace() - 1.0) / 2.0, -1.0, 1.0);
  return std::acos(cos_angle) * 180.0 / M_PI;
}

}  // namespace station::core
