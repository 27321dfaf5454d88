// Rigid-body fit of a tracked tool to its triangulated markers.
#pragma once

#include <Eigen/Core>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "core/result.h"
#include "core/rigid_transform.h"

namespace station::core {

// A tracked tool: marker positions and the tip in the tool's own frame (mm).
// The drawn shape of a tool's shaft (spec section 6), tool frame: from the
// tip along `axis` (unit) for `length_mm`.
struct ToolShaft {
  Eigen::Vector3d axis = Eigen::Vector3d::UnitY();
  double length_mm = 0.0;
  double diameter_mm = 0.0;
};

struct ToolDefinition {
  std::string name = "probe";
  std::map<int, Eigen::Vector3d> markers_in_tool;  // by marker id
  Eigen::Vector3d tip_in_tool = Eigen::Vector3d::Zero();
  std::optional<ToolShaft> shaft;  // optional in tool.json
  std::string material;            // optional in tool.json, e.g. "steel"; "" when absent
  // Optional "role": "" for an instrument, kReferenceRole for the reference
  // tool fixed to the phantom (dynamic reference frame): the registration is
  // kept relative to it. At most one per tool set.
  std::string role;
  bool is_reference() const { return role == kReferenceRole; }
  static constexpr const char* kReferenceRole = "reference";
};

// The thesis probe (Table 2, calliper values, section 4.9.2).
ToolDefinition ThesisProbe();

// A second demo tool, "scope" (a 4 mm arthroscope): the probe's four colour
// classes (ids 1..4) on another geometry, every same-id distance at least
// 6 mm from the probe's, marker 4 out of the others' plane; the simulated
// rig's second tool (spec section 6: tools share colour classes).
ToolDefinition DemoScope();

// The demo reference tool, "reference" (role "reference"): four markers of
// the same colour classes on a 15 cm plate screwed to the phantom (its
// rotation noise, times the distance to the anatomy, adds to every tip in
// CT coordinates: a reference is made large), every same-id distance at
// least 10 mm from the probe's and the scope's; its origin ("tip") is the
// screw's end, 30 mm below the plate.
ToolDefinition DemoReference();

// Least-squares rotation + translation (no scale) taking `from` onto `to`
// (Umeyama 1991, via Eigen::umeyama). Error for < 3 points, degenerate
// (collinear) sets or size mismatch.
Result<RigidTransform> FitRigidTransform(const std::vector<Eigen::Vector3d>& from,
                                         const std::vector<Eigen::Vector3d>& to);

struct ToolFitOptions {
  // With >= 4 markers seen, the worst marker is dropped when its residual
  // exceeds this and the fit without it is better.
  double outlier_threshold_mm = 2.0;
  // Poses whose RMS residual exceeds this are rejected.
  double max_rms_mm = 3.0;
};

struct ToolPose {
  RigidTransform world_from_tool;
  Eigen::Vector3d tip_in_world;
  double rms_mm = 0.0;
  std::vector<int> markers_used;
  std::optional<int> rejected_marker;
  std::map<int, double> residuals_mm;
};

// Fits `tool` to the markers seen (by id, world mm). nullopt when fewer than
// 3 known markers are seen, the set is degenerate, or the fit RMS exceeds
// options.max_rms_mm.
std::optional<ToolPose> FitTool(const ToolDefinition& tool,
                                const std::map<int, Eigen::Vector3d>& markers_in_world,
                                const ToolFitOptions& options = {});

}  // namespace station::core
