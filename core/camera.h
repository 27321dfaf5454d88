// Camera models: pinhole with Brown-Conrady distortion (OpenCV's k1 k2 p1 p2
// k3), and a plain 3x4 DLT projection. Pixel coordinates follow OpenCV: the
// origin is the centre of the top-left pixel, u right, v down.
#pragma once

#include <Eigen/Core>
#include <optional>
#include <string>

#include "core/result.h"
#include "core/rigid_transform.h"

namespace station::core {

using Matrix34d = Eigen::Matrix<double, 3, 4>;

// Brown-Conrady radial + tangential coefficients, in OpenCV's order.
struct Distortion {
  double k1 = 0, k2 = 0, p1 = 0, p2 = 0, k3 = 0;

  bool IsZero() const { return k1 == 0 && k2 == 0 && p1 == 0 && p2 == 0 && k3 == 0; }
  // Maps ideal normalised coordinates (x/z, y/z) to distorted ones
  // (OpenCV's model, Brown 1966).
  Eigen::Vector2d Apply(const Eigen::Vector2d& normalised) const;
};

struct UndistortOptions {
  int max_iterations = 50;
  double tolerance = 1e-12;  // on the squared normalised-coordinate step
};

// Intrinsics of one camera: K, distortion and the image size in pixels.
struct Intrinsics {
  int width = 0;
  int height = 0;
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  Distortion distortion;

  // Distorted pixel of a point in the camera frame; nullopt behind the camera.
  std::optional<Eigen::Vector2d> ProjectFromCamera(const Eigen::Vector3d& point_in_camera) const;
  // Inverts the distortion by fixed-point iteration (as cv::undistortPoints)
  // and returns the ideal normalised coordinates. Error if it fails to converge.
  Result<Eigen::Vector2d> UndistortToNormalised(const Eigen::Vector2d& distorted_px,
                                                const UndistortOptions& options = {}) const;
  // The ideal (undistorted) pixel: K * normalised.
  Result<Eigen::Vector2d> UndistortPixel(const Eigen::Vector2d& distorted_px,
                                         const UndistortOptions& options = {}) const;
  bool Contains(const Eigen::Vector2d& px) const {
    return px.x() >= -0.5 && px.y() >= -0.5 && px.x() <= width - 0.5 && px.y() <= height - 0.5;
  }
};

// One calibrated camera of the rig: either a full model (intrinsics + pose)
// or, as the thesis' DLT produces, only a 3x4 projection P without distortion.
class Camera {
 public:
  static Camera FromModel(std::string name, Intrinsics intrinsics, RigidTransform camera_from_world,
                          double rms_px = 0.0);
  static Camera FromProjection(std::string name, int width, int height, const Matrix34d& P,
                               double rms_px = 0.0);

  const std::string& name() const { return name_; }
  int width() const { return width_; }
  int height() const { return height_; }
  double rms_px() const { return rms_px_; }
  void set_rms_px(double rms_px) { rms_px_ = rms_px; }
  bool has_model() const { return has_model_; }
  // Precondition: has_model().
  const Intrinsics& intrinsics() const;
  const RigidTransform& camera_from_world() const;

  // P for ideal (undistorted) pixels: K [R | t], or the DLT matrix itself.
  const Matrix34d& ideal_projection() const { return ideal_projection_; }
  // Raw (distorted) pixel of a world point; nullopt behind the camera.
  std::optional<Eigen::Vector2d> Project(const Eigen::Vector3d& point_in_world) const;
  // Raw pixel -> ideal pixel for ideal_projection() (identity for DLT cameras).
  Result<Eigen::Vector2d> Undistort(const Eigen::Vector2d& raw_px) const;
  // Camera centre in world coordinates.
  Eigen::Vector3d CentreInWorld() const;
  bool Contains(const Eigen::Vector2d& px) const {
    return px.x() >= -0.5 && px.y() >= -0.5 && px.x() <= width_ - 0.5 && px.y() <= height_ - 0.5;
  }

 private:
  std::string name_;
  int width_ = 0;
  int height_ = 0;
  double rms_px_ = 0.0;
  bool has_model_ = false;
  Intrinsics intrinsics_;
  RigidTransform camera_from_world_;
  Matrix34d ideal_projection_ = Matrix34d::Zero();
};

// Projects a homogeneous world point with P; nullopt if it lies on or behind
// the principal plane (w <= 0 for P with positive depth orientation).
std::optional<Eigen::Vector2d> ProjectWithMatrix(const Matrix34d& P, const Eigen::Vector3d& x);

}  // namespace station::core
