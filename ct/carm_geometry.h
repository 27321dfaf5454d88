// C-arm geometry: DICOM positioner angles to a 3x4 projection matrix P from
// CT patient coordinates (LPS, mm) to image pixels, and its registration to
// the tracking world.
#pragma once

#include <Eigen/Core>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "core/result.h"
#include "core/rigid_transform.h"
#include "ct/volume.h"

namespace station::ct {

// Conventions (docs/ct.md has the figure in words):
// * Angles follow DICOM PS3.3 C.8.7.5.1.2 (Positioner Primary/Secondary
//   Angle) and name where the DETECTOR is: orbital (primary) is positive
//   towards the patient's left (LAO), angular (secondary) positive towards the
//   head (CRA). At (0, 0), the AP view, the source is posterior and the
//   detector anterior of a supine patient; the beam runs posterior->anterior.
// * Unit vector from the isocentre to the detector, in LPS:
//     d = (sin(orbital) cos(angular), -cos(orbital) cos(angular), sin(angular))
//   i.e. d = Rz(orbital) Rx(-angular) (0, -1, 0).
// * Image axes: u (right) = Rz(orbital) Rx(-angular) (1, 0, 0), v (down) =
//   Rz(orbital) Rx(-angular) (0, 0, -1). At AP the patient's left is on the
//   image right and the head at the top: the radiological display, as if
//   looking at the patient from the detector side.
// * Pixels follow OpenCV: (0, 0) is the centre of the top-left pixel; the
//   principal point (the foot of the source on the detector) is the image
//   centre ((W - 1) / 2, (H - 1) / 2).
struct CarmGeometry {
  double sdd_mm = 1020.0;      // source to detector (image plane)
  double sid_mm = 700.0;       // source to isocentre (rotation centre)
  double detector_mm = 300.0;  // side of the square detector
  core::Status Validate() const;
};

// One C-arm position. Angles in degrees per the conventions above.
struct ViewSpec {
  std::string id;     // "ap", "lao45", ...
  std::string label;  // "AP", "LAO 45", ...
  double orbital_deg = 0.0;
  double angular_deg = 0.0;
};

// AP, LAO 45, RAO 45, lateral (detector at the patient's left, LAO 90),
// inlet (CRA 40) and outlet (CAU 40).
std::vector<ViewSpec> DefaultPresets();

// Parses a preset list `[{"id","label","orbital","angular"}, ...]`.
core::Result<std::vector<ViewSpec>> ParseViewSpecs(const nlohmann::json& json);

// A rendered C-arm view. P maps CT patient LPS mm (homogeneous) to pixels:
// (u, v, 1) ~ P (x, y, z, 1). pixel_mm is the detector pixel pitch.
struct View {
  std::string id;
  std::string label;
  double orbital_deg = 0.0;
  double angular_deg = 0.0;
  int width = 0;
  int height = 0;
  Eigen::Matrix<double, 3, 4> P = Eigen::Matrix<double, 3, 4>::Zero();
  double sdd_mm = 0.0;
  double sid_mm = 0.0;
  double pixel_mm = 0.0;
  Eigen::Vector3d isocentre_mm = Eigen::Vector3d::Zero();  // CT LPS
};

// The unit vectors of a C-arm pose in LPS: towards the detector, image right
// and image down.
struct CarmAxes {
  Eigen::Vector3d to_detector;
  Eigen::Vector3d u;
  Eigen::Vector3d v;
};
CarmAxes CarmAxesFor(double orbital_deg, double angular_deg);

// Builds the view of `spec` around `isocentre_mm`. The square detector's side
// spans max(width, height) pixels. Preconditions (STATION_CHECK): geometry
// valid, width and height in [1, 8192].
View MakeView(const CarmGeometry& geometry, const ViewSpec& spec,
              const Eigen::Vector3d& isocentre_mm, int width, int height);
// As above with the isocentre at the centre of the volume's voxel grid.
View MakeView(const CarmGeometry& geometry, const ViewSpec& spec, const Volume& volume, int width,
              int height);

// P for points in the tracking world: P_world = P_ct * [ct_from_world].
Eigen::Matrix<double, 3, 4> PWorld(const View& view, const core::RigidTransform& ct_from_world);

// Pixel of a point, or nullopt when it lies behind (or at) the source plane.
std::optional<Eigen::Vector2d> Project(const Eigen::Matrix<double, 3, 4>& P,
                                       const Eigen::Vector3d& point);

// Source (camera centre) of P: the point with P (c, 1) = 0.
Eigen::Vector3d SourceOf(const Eigen::Matrix<double, 3, 4>& P);

// `{"width","height","P","sdd_mm","sid_mm","pixel_mm"}` (spec section 5,
// view.json) plus id, label and angles {"orbital","angular"} (section 3).
nlohmann::json ViewJson(const View& view);

}  // namespace station::ct
