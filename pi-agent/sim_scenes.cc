// The set-up scenes of the `sim:` source.
#include "pi-agent/sim_scenes.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>

namespace station::agent {

core::Result<SimScene> ParseSimScene(const std::string& name) {
  if (name == "probe") return SimScene::kProbe;
  if (name == "wand") return SimScene::kWand;
  if (name == "frame") return SimScene::kFrame;
  if (name == "pivot") return SimScene::kPivot;
  if (name == "touch") return SimScene::kTouch;
  return core::Fail("sim: scene: expected probe, wand, frame, pivot or touch, got '" + name + "'");
}

SetupScene::SetupScene(SimScene scene, SetupSceneOptions options, core::ToolDefinition tool,
                       core::RigidTransform rest, ProbePath motion, Eigen::Matrix3d stage_axes)
    : scene_(scene),
      options_(std::move(options)),
      tool_(std::move(tool)),
      rest_(rest),
      motion_(std::move(motion)),
      stage_axes_(stage_axes) {}

std::vector<Sphere> SetupScene::Spheres(double t_s, core::RigidTransform* world_from_tool) const {
  switch (scene_) {
    case SimScene::kWand:
      return Wand(t_s);
    case SimScene::kFrame: {
      std::vector<Sphere> spheres;
      for (const auto& [id, xyz] : options_.frame.points)
        spheres.push_back({options_.frame_id, xyz, 6.35, MarkerColour(options_.frame_id)});
      return spheres;
    }
    case SimScene::kPivot:
      *world_from_tool = Pivot(t_s);
      break;
    case SimScene::kTouch:
      *world_from_tool = Touch(t_s);
      break;
    case SimScene::kProbe:
      *world_from_tool = motion_.WorldFromTool(t_s);
      break;
  }
  return SceneRenderer::ToolSpheres(tool_, *world_from_tool);
}

std::vector<Sphere> SetupScene::Wand(double t_s) const {
  // The centre wanders through the workspace; the wand turns in the plane
  // facing the cameras and tilts up to ~35 degrees out of it, so that both
  // ends stay apart in every image while the directions vary.
  const core::RigidTransform on_path = motion_.WorldFromTool(t_s);
  const Eigen::Vector3d centre =
      options_.wand_on_markers ? Eigen::Vector3d(on_path * MarkersCentroid()) : on_path.translation;
  const double azimuth = 0.9 * t_s;
  const double elevation = 0.6 * std::sin(0.37 * t_s);
  const Eigen::Vector3d in_stage(std::cos(azimuth) * std::cos(elevation),
                                 std::sin(azimuth) * std::cos(elevation), std::sin(elevation));
  const Eigen::Vector3d half = 0.5 * options_.wand_length_mm * (stage_axes_ * in_stage);
  return {{options_.wand_ids[0], centre - half, 6.35, MarkerColour(options_.wand_ids[0])},
          {options_.wand_ids[1], centre + half, 6.35, MarkerColour(options_.wand_ids[1])}};
}

Eigen::Vector3d SetupScene::MarkersCentroid() const {
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  for (const auto& [id, p] : tool_.markers_in_tool) sum += p;
  return sum / static_cast<double>(std::max<size_t>(1, tool_.markers_in_tool.size()));
}

core::RigidTransform SetupScene::Pivot(double t_s) const {
  // The shaft leans pivot_tilt_deg from its rest direction, the lean going
  // round once every ~16 s, with a slow twist about the shaft: a technician
  // circling the probe in a divot, slowly (as the pivot step asks). The tip
  // never moves.
  const Eigen::Vector3d tip = rest_ * tool_.tip_in_tool;
  const Eigen::Vector3d lean_axis =
      stage_axes_ * Eigen::Vector3d(std::cos(0.4 * t_s), std::sin(0.4 * t_s), 0.0);
  const double tilt = options_.pivot_tilt_deg * M_PI / 180.0;
  // The twist is about the shaft: from the tip towards the markers. (Not
  // from the tool origin to the tip: for a tool whose origin is its tip that
  // is the zero vector, and AngleAxis about it scales instead of rotating.)
  const Eigen::Vector3d shaft =
      (rest_.rotation * (MarkersCentroid() - tool_.tip_in_tool)).normalized();
  const Eigen::Matrix3d R =
      Eigen::AngleAxisd(tilt, lean_axis).toRotationMatrix() *
      Eigen::AngleAxisd(0.15 * std::sin(0.3 * t_s), shaft).toRotationMatrix() * rest_.rotation;
  core::RigidTransform pose;
  pose.rotation = R;
  pose.translation = tip - R * tool_.tip_in_tool;
  return pose;
}

core::RigidTransform SetupScene::Touch(double t_s) const {
  // Half of each period resting on the point, half lifted 40 mm towards the
  // cameras along a smooth arc, each touch in a slightly different attitude.
  const double period = options_.touch_period_s;
  const double phase = std::fmod(t_s, period) / period;
  const auto touch = static_cast<int64_t>(std::floor(t_s / period));
  const double lift = phase < 0.5 ? 0.0 : std::sin((phase - 0.5) * M_PI);
  const double attitude = 0.08 * std::sin(1.7 * static_cast<double>(touch));
  const Eigen::Vector3d tip = rest_ * tool_.tip_in_tool;
  const Eigen::Vector3d towards_cameras = -(stage_axes_.col(2));
  const Eigen::Matrix3d R =
      Eigen::AngleAxisd(attitude, stage_axes_.col(0)).toRotationMatrix() * rest_.rotation;
  core::RigidTransform pose;
  pose.rotation = R;
  pose.translation = tip + 40.0 * lift * towards_cameras - R * tool_.tip_in_tool;
  return pose;
}

}  // namespace station::agent
