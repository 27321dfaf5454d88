// Rigid transforms between named frames. A transform `b_from_a` maps points
// expressed in frame a to frame b: x_in_b = b_from_a * x_in_a, and chains read
// a_from_c = a_from_b * b_from_c.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <ostream>

namespace station::core {

struct RigidTransform {
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();

  static RigidTransform Identity() { return {}; }
  static RigidTransform FromQuaternion(const Eigen::Quaterniond& q, const Eigen::Vector3d& t) {
    return {q.normalized().toRotationMatrix(), t};
  }

  Eigen::Vector3d operator*(const Eigen::Vector3d& point) const {
    return rotation * point + translation;
  }
  RigidTransform operator*(const RigidTransform& other) const {
    return {rotation * other.rotation, rotation * other.translation + translation};
  }
  RigidTransform Inverse() const {
    const Eigen::Matrix3d rt = rotation.transpose();
    return {rt, -rt * translation};
  }
  // Unit quaternion with w >= 0 (the sign the protocol uses).
  Eigen::Quaterniond Quaternion() const {
    Eigen::Quaterniond q(rotation);
    q.normalize();
    if (q.w() < 0) q.coeffs() *= -1.0;
    return q;
  }
  // 3x4 [R | t].
  Eigen::Matrix<double, 3, 4> Matrix3x4() const {
    Eigen::Matrix<double, 3, 4> m;
    m << rotation, translation;
    return m;
  }
};

// Readable test output (GoogleTest picks this up by ADL).
void PrintTo(const RigidTransform& t, std::ostream* os);

// Angle of the rotation between two transforms, in degrees.
double RotationAngleDeg(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b);

}  // namespace station::core
