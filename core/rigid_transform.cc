// Rigid transform helpers.
#include "core/rigid_transform.h"

#include <cmath>

namespace station::core {

double RotationAngleDeg(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  // Via the quaternion: acos of the trace loses precision for small angles.
  const Eigen::Quaterniond q(Eigen::Matrix3d(a.transpose() * b));
  return 2.0 * std::atan2(q.vec().norm(), std::abs(q.w())) * 180.0 / M_PI;
}

void PrintTo(const RigidTransform& t, std::ostream* os) {
  const Eigen::Quaterniond q = t.Quaternion();
  *os << "{q=[" << q.w() << ", " << q.x() << ", " << q.y() << ", " << q.z() << "], t=["
      << t.translation.x() << ", " << t.translation.y() << ", " << t.translation.z() << "]}";
}

}  // namespace station::core
