// What a `sim:` camera shows besides the moving probe: the objects a
// technician holds in front of the cameras while setting a station up (a
// wand, the calibration frame or an L-shaped ground plane, the probe
// pivoting in a divot or touching one point again and again). Pure: a
// function of time, so agents rendering different cameras of one rig
// render the same instant.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "core/files.h"
#include "core/result.h"
#include "core/rigid_fit.h"
#include "core/rigid_transform.h"
#include "pi-agent/synthetic_scene.h"

namespace station::agent {

enum class SimScene { kProbe, kWand, kFrame, kPivot, kTouch };

// "probe", "wand", "frame", "pivot", "touch"; error names the known ones.
core::Result<SimScene> ParseSimScene(const std::string& name);

struct SetupSceneOptions {
  double wand_length_mm = 250.0;  // between the two end markers' centres
  int wand_ids[2] = {1, 2};
  // The wand's centre follows the motion path's tool origin (false: the
  // probe's tip, ~150 mm below its markers, which a 750 mm rig keeps in
  // view) or the probe markers' centroid (true: the middle of the views,
  // for a close rig whose field is too small for the tip's offset).
  bool wand_on_markers = false;
  core::PointSet frame;  // kFrame: the markers, world mm (the frame defines the world)
  int frame_id = 1;      // the frame markers' colour class
  double pivot_tilt_deg = 20.0;
  double touch_period_s = 3.0;  // one touch (rest, lift, back) per period
};

class SetupScene {
 public:
  // `rest`: the probe's rest pose (facing the cameras) at the workspace
  // centre; `motion`: a smooth path through the workspace (for the wand's
  // centre); `stage_axes`: world_from_stage rotation (z away from the cameras).
  SetupScene(SimScene scene, SetupSceneOptions options, core::ToolDefinition tool,
             core::RigidTransform rest, ProbePath motion, Eigen::Matrix3d stage_axes);

  SimScene scene() const { return scene_; }
  // The spheres at time t_s; `world_from_tool` gets the probe's pose for the
  // scenes that show it (probe, pivot, touch), else stays untouched.
  std::vector<Sphere> Spheres(double t_s, core::RigidTransform* world_from_tool) const;

 private:
  std::vector<Sphere> Wand(double t_s) const;
  Eigen::Vector3d MarkersCentroid() const;  // the tool's markers' centroid, tool mm
  core::RigidTransform Pivot(double t_s) const;
  core::RigidTransform Touch(double t_s) const;

  SimScene scene_;
  SetupSceneOptions options_;
  core::ToolDefinition tool_;
  core::RigidTransform rest_;
  ProbePath motion_;
  Eigen::Matrix3d stage_axes_;
};

}  // namespace station::agent
