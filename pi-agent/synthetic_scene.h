// Renders the thesis probe (four coloured 12.7 mm spheres) as a camera of a
// calibration would see it, with ground truth, for the `sim:` frame source,
// the tests and the benchmark.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <opencv2/core.hpp>
#include <vector>

#include "core/camera.h"
#include "core/result.h"
#include "core/rigid_fit.h"
#include "core/rigid_transform.h"

namespace station::agent {

// A sphere in the world; id 0 is an occluder (no ground truth).
struct Sphere {
  int id = 0;
  Eigen::Vector3d centre_in_world = Eigen::Vector3d::Zero();
  double radius_mm = 6.35;
  cv::Vec3b bgr = {128, 128, 128};
};

struct MarkerTruth {
  int id = 0;
  // Centroid of the sphere's whole silhouette (as if nothing occluded it),
  // in raw (distorted) pixels, measured on the supersampled rendering. Under
  // perspective this is not the projection of the sphere's centre.
  double u = 0, v = 0;
  double area_px = 0;           // silhouette area, unoccluded
  double radius_px = 0;         // sqrt(area / pi)
  double visible_fraction = 0;  // visible / unoccluded silhouette area
  Eigen::Vector2d centre_projection = Eigen::Vector2d::Zero();  // Camera::Project(centre)
  bool in_image = false;  // silhouette entirely inside the image
};

struct SceneOptions {
  double noise_sigma = 2.0;  // Gaussian noise per channel, 8-bit levels
  int supersample = 4;       // samples per pixel side at silhouette edges
  int clutter = 24;          // dim, unsaturated background shapes
  int decoys = 0;            // bright marker-coloured shapes that are not round
  double ambient = 0.45;     // shading: ambient + diffuse * max(0, n.l)
  double diffuse = 0.55;
  bool draw_shaft = true;  // the probe's grey shaft behind the markers
  uint64_t seed = 1;
  // Large dark rectangles (rotated, 8-25% of the width) whose colours pass
  // DefaultMarkerConfig(): marker hues, saturated, V 50-70, as painted
  // furniture or cloth in a dim room. Markers touching one must still be found.
  int clutter_rects = 0;
  // Background photograph (CV_8UC3, any size; scaled and centre-cropped to
  // fill the image) in place of the dark gradient; clutter is drawn over it.
  cv::Mat photo;
  // Centroid noise: each marker sphere is drawn with its image moved by a
  // Gaussian shift of this SD per axis (pixels), drawn afresh per frame and
  // camera, as a segmenter's centroid noise is usually quoted (issue 13's
  // 0.5 px). The truth keeps the unmoved centre and its projection.
  double centroid_noise_px = 0.0;
};

// Marker colours of the thesis probe (BGR), inside DefaultMarkerConfig().
cv::Vec3b MarkerColour(int id);

class SceneRenderer {
 public:
  SceneRenderer(core::Camera camera, SceneOptions options);

  const core::Camera& camera() const { return camera_; }
  const cv::Mat& background() const { return background_; }

  // Renders spheres (depth-tested, shaded, anti-aliased) over the
  // background scaled by `light_gain`, then adds noise; `noise_offset`
  // picks the window of the precomputed noise field (any integers).
  cv::Mat Render(const std::vector<Sphere>& spheres, double light_gain, int noise_offset_x,
                 int noise_offset_y, std::vector<MarkerTruth>* truth,
                 const core::RigidTransform* world_from_tool = nullptr) const;

  // The four marker spheres of `tool` at a pose.
  static std::vector<Sphere> ToolSpheres(const core::ToolDefinition& tool,
                                         const core::RigidTransform& world_from_tool,
                                         double diameter_mm = 12.7);

 private:
  // One image shift per sphere (pixels) for options_.centroid_noise_px; empty without.
  std::vector<Eigen::Vector2d> CentroidShifts(size_t count, int noise_offset_x,
                                              int noise_offset_y) const;

  core::Camera camera_;
  SceneOptions options_;
  cv::Mat background_;  // CV_8UC3
  // Gaussian noise split into its positive and negative parts (CV_8UC3, larger
  // than the image by kNoiseMargin): two saturating 8-bit passes add it as
  // fast as a copy, where a mixed 8/16-bit cv::add is several times slower.
  cv::Mat noise_up_, noise_down_;
};

// Poses of the probe along a path, as a function of time. The path lives in
// a "stage" frame: origin where the probe's marker centroid rests, z
// pointing away from the camera(s), x roughly along the image's u. At rest
// the probe's marker plane faces -z (the cameras).
enum class PathKind { kFigure8, kRandom, kStatic };

class ProbePath {
 public:
  // Stage `distance_mm` along the camera's optical axis, axes of the camera.
  ProbePath(const core::Camera& camera, PathKind kind, double distance_mm, uint64_t seed,
            const core::ToolDefinition& tool);
  // Explicit stage (see RigStage); `distance_mm` and `camera` scale the
  // motion to the field of view.
  ProbePath(const core::Camera& camera, const core::RigidTransform& world_from_stage, PathKind kind,
            double distance_mm, uint64_t seed, const core::ToolDefinition& tool);
  core::RigidTransform WorldFromTool(double t_s) const;

 private:
  PathKind kind_;
  core::RigidTransform world_from_stage_;
  Eigen::Vector3d markers_centroid_in_tool_;
  double distance_mm_;
  double half_width_mm_, half_height_mm_;
  double freq_[6] = {}, phase_[6] = {};
};

// A stage every camera of a rig sees: origin at the point closest (least
// squares) to all optical axes, z along their mean viewing direction, x along
// the first camera's x made orthogonal to z. Agents rendering different
// cameras of one calibration with the same path and seed thus render the
// same world pose. `mean_distance_mm` receives the mean camera-to-origin
// distance. Error for fewer than two cameras with a model, or parallel axes.
core::Result<core::RigidTransform> RigStage(const std::vector<core::Camera>& cameras,
                                            double* mean_distance_mm);

// The camera used when `sim:` names no calibration: 1280x720, f = 1000 px,
// mild barrel distortion, at the world origin looking along +z.
core::Camera DefaultSimCamera(int width = 1280, int height = 720);

}  // namespace station::agent
