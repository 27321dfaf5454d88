// Direct Linear Transform camera calibration from 3D-2D correspondences and
// the decomposition of a projection matrix into K, R, t.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "core/camera.h"
#include "core/result.h"

namespace station::core {

struct DltResult {
  Matrix34d P;          // scaled so that P(2,3) > 0 and ||P(2,0:2)|| = 1
  double rms_px = 0.0;  // reprojection RMS over the input points
  std::vector<double> residuals_px;
};

// Estimates P from >= 6 non-coplanar points (Hartley & Zisserman, Alg. 7.1,
// with Hartley's isotropic normalisation of both point sets). Errors name what
// is wrong: too few points, coplanar / collinear points, mismatched sizes.
Result<DltResult> CalibrateDlt(const std::vector<Eigen::Vector3d>& points_in_world,
                               const std::vector<Eigen::Vector2d>& pixels);

struct DecomposedProjection {
  Eigen::Matrix3d K;  // upper triangular, K(2,2) = 1, positive diagonal
  RigidTransform camera_from_world;
};

// P = K [R | t] via RQ decomposition of P's left 3x3 (H&Z 6.2.4).
Result<DecomposedProjection> DecomposeProjection(const Matrix34d& P);

// Returns an error if the points are (nearly) coplanar or collinear: the
// smallest singular value of the centred cloud relative to the largest.
Status CheckNonCoplanar(const std::vector<Eigen::Vector3d>& points, double min_ratio = 1e-3);

}  // namespace station::core
