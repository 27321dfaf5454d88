// N-view triangulation of one point from ideal (undistorted) pixels.
#pragma once

#include <Eigen/Core>
#include <optional>
#include <vector>

#include "core/camera.h"

namespace station::core {

// One view of a point: the camera's ideal projection and the ideal pixel.
struct ViewObservation {
  Matrix34d P;
  Eigen::Vector2d pixel;
};

struct TriangulationOptions {
  int max_iterations = 10;         // Gauss-Newton steps after the linear solution
  double min_ray_angle_deg = 1.0;  // below this the rays are "parallel": no answer
};

struct Triangulated {
  Eigen::Vector3d point_in_world;
  std::vector<double> residuals_px;  // per view, same order as the input
  double rms_px = 0.0;
};

// Homogeneous linear triangulation (H&Z 12.2, DLT method), no refinement.
std::optional<Eigen::Vector3d> TriangulateLinear(const std::vector<ViewObservation>& views);

// Linear solution refined by Gauss-Newton on the reprojection error. Returns
// nothing for fewer than two views, near-parallel rays, or a point behind a
// camera.
std::optional<Triangulated> Triangulate(const std::vector<ViewObservation>& views,
                                        const TriangulationOptions& options = {});

}  // namespace station::core
