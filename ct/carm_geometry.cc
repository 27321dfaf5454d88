// C-arm projection matrices: a pinhole camera at the X-ray source looking at
// the detector, P = K [R | -R s] (Hartley & Zisserman, Multiple View Geometry,
// 2nd ed., eq. 6.8).
#include "ct/carm_geometry.h"

#include <cmath>
#include <numbers>

#include "core/check.h"

namespace station::ct {

using core::Fail;

core::Status CarmGeometry::Validate() const {
  if (!(sdd_mm > 0) || !(sid_mm > 0) || !(detector_mm > 0) || !std::isfinite(sdd_mm) ||
      !std::isfinite(sid_mm) || !std::isfinite(detector_mm)) {
    return Fail("C-arm geometry: distances must be positive and finite");
  }
  if (sid_mm >= sdd_mm) return Fail("C-arm geometry: the isocentre must lie before the detector");
  return core::OkStatus();
}

std::vector<ViewSpec> DefaultPresets() {
  return {
      {"ap", "AP", 0.0, 0.0},
      {"lao45", "LAO 45", 45.0, 0.0},
      {"rao45", "RAO 45", -45.0, 0.0},
      {"lateral", "Lateral", 90.0, 0.0},
      {"inlet", "Inlet (CRA 40)", 0.0, 40.0},
      {"outlet", "Outlet (CAU 40)", 0.0, -40.0},
  };
}

core::Result<std::vector<ViewSpec>> ParseViewSpecs(const nlohmann::json& json) {
  if (!json.is_array() || json.empty()) return Fail("view presets: expected a non-empty array");
  std::vector<ViewSpec> specs;
  for (const auto& item : json) {
    if (!item.is_object() || !item.contains("id") || !item["id"].is_string() ||
        !item.contains("orbital") || !item["orbital"].is_number() || !item.contains("angular") ||
        !item["angular"].is_number()) {
      return Fail(
          "view presets: each entry needs \"id\" (string), \"orbital\" and \"angular\" "
          "(degrees)");
    }
    ViewSpec spec;
    spec.id = item["id"].get<std::string>();
    spec.label = item.value("label", spec.id);
    spec.orbital_deg = item["orbital"].get<double>();
    spec.angular_deg = item["angular"].get<double>();
    if (spec.id.empty() || !std::isfinite(spec.orbital_deg) || !std::isfinite(spec.angular_deg) ||
        std::abs(spec.orbital_deg) > 360 || std::abs(spec.angular_deg) > 90) {
      return Fail(std::string("view presets: bad entry '") + spec.id +
                  "' (angular must be within +-90)");
    }
    for (const auto& other : specs) {
      if (other.id == spec.id)
        return Fail(std::string("view presets: duplicate id '") + spec.id + "'");
    }
    specs.push_back(spec);
  }
  return specs;
}

CarmAxes CarmAxesFor(double orbital_deg, double angular_deg) {
  constexpr double kDeg = std::numbers::pi / 180.0;
  const Eigen::Matrix3d rotation =
      (Eigen::AngleAxisd(orbital_deg * kDeg, Eigen::Vector3d::UnitZ()) *
       Eigen::AngleAxisd(-angular_deg * kDeg, Eigen::Vector3d::UnitX()))
          .toRotationMatrix();
  return {rotation * Eigen::Vector3d(0, -1, 0), rotation * Eigen::Vector3d(1, 0, 0),
          rotation * Eigen::Vector3d(0, 0, -1)};
}

View MakeView(const CarmGeometry& geometry, const ViewSpec& spec,
              const Eigen::Vector3d& isocentre_mm, int width, int height) {
  const core::Status valid = geometry.Validate();
  STATION_CHECK(valid.ok(), "MakeView: " + valid.error().message);
  STATION_CHECK(width >= 1 && height >= 1 && width <= 8192 && height <= 8192,
                "MakeView: image size out of range");
  View view;
  view.id = spec.id;
  view.label = spec.label;
  view.orbital_deg = spec.orbital_deg;
  view.angular_deg = spec.angular_deg;
  view.width = width;
  view.height = height;
  view.sdd_mm = geometry.sdd_mm;
  view.sid_mm = geometry.sid_mm;
  view.pixel_mm = geometry.detector_mm / std::max(width, height);
  view.isocentre_mm = isocentre_mm;

  const CarmAxes axes = CarmAxesFor(spec.orbital_deg, spec.angular_deg);
  const Eigen::Vector3d source = isocentre_mm - geometry.sid_mm * axes.to_detector;
  // Camera frame: x along u, y along v, z towards the detector (depth).
  Eigen::Matrix3d camera_from_patient;
  camera_from_patient.row(0) = axes.u.transpose();
  camera_from_patient.row(1) = axes.v.transpose();
  camera_from_patient.row(2) = axes.to_detector.transpose();
  const double f = geometry.sdd_mm / view.pixel_mm;  // focal length in pixels
  Eigen::Matrix3d k;
  k << f, 0, 0.5 * (width - 1), 0, f, 0.5 * (height - 1), 0, 0, 1;
  Eigen::Matrix<double, 3, 4> rt;
  rt << camera_from_patient, -camera_from_patient * source;
  view.P = k * rt;
  return view;
}

View MakeView(const CarmGeometry& geometry, const ViewSpec& spec, const Volume& volume, int width,
              int height) {
  return MakeView(geometry, spec, volume.CentreMm(), width, height);
}

Eigen::Matrix<double, 3, 4> PWorld(const View& view, const core::RigidTransform& ct_from_world) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = ct_from_world.rotation;
  m.topRightCorner<3, 1>() = ct_from_world.translation;
  return view.P * m;
}

std::optional<Eigen::Vector2d> Project(const Eigen::Matrix<double, 3, 4>& P,
                                       const Eigen::Vector3d& point) {
  const Eigen::Vector3d h = P * point.homogeneous();
  if (!(h.z() > 1e-9)) return std::nullopt;
  return Eigen::Vector2d(h.x() / h.z(), h.y() / h.z());
}

Eigen::Vector3d SourceOf(const Eigen::Matrix<double, 3, 4>& P) {
  return -P.leftCols<3>().inverse() * P.col(3);
}

nlohmann::json ViewJson(const View& view) {
  nlohmann::json p = nlohmann::json::array();
  for (int r = 0; r < 3; ++r) {
    p.push_back({view.P(r, 0), view.P(r, 1), view.P(r, 2), view.P(r, 3)});
  }
  return {{"id", view.id},
          {"label", view.label},
          {"angles", {{"orbital", view.orbital_deg}, {"angular", view.angular_deg}}},
          {"width", view.width},
          {"height", view.height},
          {"P", p},
          {"sdd_mm", view.sdd_mm},
          {"sid_mm", view.sid_mm},
          {"pixel_mm", view.pixel_mm}};
}

}  // namespace station::ct
