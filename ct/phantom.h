// Procedural hip phantom: a right hemipelvis with acetabulum and a proximal
// femur in realistic HU, soft tissue, skin and metal fiducial beads.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "core/result.h"
#include "ct/volume.h"

namespace station::ct {

struct Fiducial {
  int id = 0;
  Eigen::Vector3d xyz_mm = Eigen::Vector3d::Zero();  // bead centre, CT LPS
};

// A named anatomical point a trainee aims at (session metric: the closest
// approach of the tip).
struct AnatomicalTarget {
  std::string name;
  Eigen::Vector3d xyz_mm = Eigen::Vector3d::Zero();  // CT LPS
};

struct PhantomOptions {
  // Voxel size; the thesis' scan was 0.15 x 0.15 x 1 mm (slow and large:
  // about 1.4 G voxels for this field of view).
  Eigen::Vector3d spacing_mm = Eigen::Vector3d(0.5, 0.5, 1.0);
  double bead_radius_mm = 1.0;
  double bead_hu = 3071.0;  // steel, at the top of a typical CT's range
  std::uint32_t seed = 7;   // trabecular texture and noise
  core::Status Validate() const;
};

struct Phantom {
  Volume volume;
  std::vector<Fiducial> fiducials;
  std::vector<AnatomicalTarget> targets;
};

// The phantom occupies x in [-100, 80], y in [-80, 80], z in [-150, 110] mm
// (LPS) with the femoral head centre at the origin; the patient's midline is
// towards +x. HU: cortical bone 1400, trabecular ~300 with texture, marrow
// 30, muscle 45, fat -90, skin 30, air -1000, beads bead_hu. Anatomy is
// built from spheres, capsules and ellipsoids as signed distances, with the
// cortical shell the outer 2 mm (5 mm on the femoral shaft).
// Precondition: options.Validate() ok.
Phantom MakeHipPhantom(const PhantomOptions& options);

// `{"points":[{"id":1,"xyz":[x,y,z]}, ...]}` (the frame.json format).
nlohmann::json FiducialsJson(const std::vector<Fiducial>& fiducials);
// `{"targets":[{"name":"...","ct":[x,y,z]}, ...]}` (targets.json).
nlohmann::json TargetsJson(const std::vector<AnatomicalTarget>& targets);

// Writes the phantom as a DICOM CT series in `folder`/dicom, its bead
// positions in `folder`/fiducials.json and its targets in
// `folder`/targets.json.
core::Status WritePhantom(const Phantom& phantom, const std::filesystem::path& folder);

}  // namespace station::ct
