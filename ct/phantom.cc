// Hip phantom from signed distance primitives (Hart, "Sphere tracing", The
// Visual Computer 12, 1996, for the sphere/capsule/ellipsoid distances).
#include "ct/phantom.h"

#include <algorithm>
#include <cmath>

#include "core/check.h"
#include "ct/dicom_io.h"
#include "ct/volume_io.h"

namespace station::ct {

using Eigen::Vector3d;

namespace {

double Sphere(const Vector3d& p, const Vector3d& c, double r) { return (p - c).norm() - r; }

double Capsule(const Vector3d& p, const Vector3d& a, const Vector3d& b, double r) {
  const Vector3d ab = b - a;
  const double t = std::clamp((p - a).dot(ab) / ab.squaredNorm(), 0.0, 1.0);
  return (p - (a + t * ab)).norm() - r;
}

// Approximate distance to an axis-aligned ellipsoid (first-order bound).
double Ellipsoid(const Vector3d& p, const Vector3d& c, const Vector3d& r) {
  const Vector3d q = (p - c).cwiseQuotient(r);
  const double k0 = q.norm();
  const double k1 = (p - c).cwiseQuotient(r.cwiseProduct(r)).norm();
  return k1 > 0 ? k0 * (k0 - 1.0) / k1 : -r.minCoeff();
}

// Smooth lattice noise in [-1, 1] (value noise on a 3 mm lattice).
double Hash(int x, int y, int z, std::uint32_t seed) {
  std::uint32_t h = seed * 0x9e3779b9u ^ static_cast<std::uint32_t>(x) * 0x85ebca6bu ^
                    static_cast<std::uint32_t>(y) * 0xc2b2ae35u ^
                    static_cast<std::uint32_t>(z) * 0x27d4eb2fu;
  h ^= h >> 15;
  h *= 0x2c1b3c6du;
  h ^= h >> 12;
  h *= 0x297a2d39u;
  h ^= h >> 15;
  return static_cast<double>(h) / 2147483647.5 - 1.0;
}

double ValueNoise(const Vector3d& p, double cell, std::uint32_t seed) {
  const Vector3d q = p / cell;
  const int x = static_cast<int>(std::floor(q.x()));
  const int y = static_cast<int>(std::floor(q.y()));
  const int z = static_cast<int>(std::floor(q.z()));
  const double fx = q.x() - x, fy = q.y() - y, fz = q.z() - z;
  double sum = 0;
  for (int c = 0; c < 8; ++c) {
    const int dx = c & 1, dy = (c >> 1) & 1, dz = (c >> 2) & 1;
    const double w = (dx ? fx : 1 - fx) * (dy ? fy : 1 - fy) * (dz ? fz : 1 - fz);
    sum += w * Hash(x + dx, y + dy, z + dz, seed);
  }
  return sum;
}

struct Anatomy {
  Vector3d head{0, 0, 0};
  double head_r = 22.0;
  Vector3d neck_end;
  Vector3d trochanter;
  Vector3d shaft_top;
  Vector3d shaft_bottom;
  Vector3d lesser_trochanter;

  Anatomy() {
    // Neck-shaft angle ~130 deg, anteversion ~15 deg (neck points anterior, -y).
    const Vector3d neck_dir = Vector3d(-0.766, -0.2, -0.643).normalized();
    neck_end = head + 50.0 * neck_dir;
    trochanter = neck_end + Vector3d(-8, 5, 10);
    shaft_top = neck_end + Vector3d(-2, 0, -5);
    shaft_bottom = Vector3d(shaft_top.x() + 12, shaft_top.y(), -145);
    lesser_trochanter = shaft_top + Vector3d(10, 8, -30);
  }

  double Femur(const Vector3d& p) const {
    return std::min({Sphere(p, head, head_r), Capsule(p, head, neck_end, 15.0),
                     Sphere(p, trochanter, 17.0), Capsule(p, shaft_top, shaft_bottom, 14.0),
                     Sphere(p, lesser_trochanter, 8.0)});
  }
  double Canal(const Vector3d& p) const {
    return Capsule(p, shaft_top + Vector3d(2, 0, -25), shaft_bottom, 8.0);
  }
  double Socket(const Vector3d& p) const { return Sphere(p, head, head_r + 2.5); }
  double Pelvis(const Vector3d& p) const {
    // Acetabular mass medial-superior of the head, opened towards lateral,
    // anterior and inferior; ilium, ischium and pubic ramus attached.
    const Vector3d opening = Vector3d(-0.7, -0.3, -0.65).normalized();
    double acetabulum = Sphere(p, head + Vector3d(8, 0, 6), 40.0);
    acetabulum = std::max(acetabulum, (p - head).dot(opening) - 6.0);
    const double ilium = std::min(Ellipsoid(p, Vector3d(18, 5, 62), Vector3d(10, 52, 48)),
                                  Capsule(p, Vector3d(10, 0, 20), Vector3d(17, 5, 55), 16.0));
    const double pubis = Capsule(p, Vector3d(20, -15, -10), Vector3d(76, -35, -22), 9.0);
    const double ischium = Capsule(p, Vector3d(14, 14, -20), Vector3d(26, 24, -58), 12.0);
    const double bone = std::min({acetabulum, ilium, pubis, ischium});
    return std::max(bone, -Socket(p));
  }
  double Body(const Vector3d& p) const {
    // Elliptic cylinder around the hip, distance approximated in the plane.
    const Vector3d c(-10, 0, p.z());
    return Ellipsoid(Vector3d(p.x(), p.y(), 0), Vector3d(c.x(), 0, 0), Vector3d(88, 72, 1e9));
  }
};

}  // namespace

core::Status PhantomOptions::Validate() const {
  if (!(spacing_mm.minCoeff() >= 0.1) || !(spacing_mm.maxCoeff() <= 10)) {
    return core::Fail("phantom: spacing must be within [0.1, 10] mm");
  }
  if (!(bead_radius_mm > 0.2 && bead_radius_mm < 5)) {
    return core::Fail("phantom: bead radius must be within (0.2, 5) mm");
  }
  return core::OkStatus();
}

Phantom MakeHipPhantom(const PhantomOptions& options) {
  const core::Status valid = options.Validate();
  STATION_CHECK(valid.ok(), "MakeHipPhantom: " + valid.error().message);
  const Vector3d lo(-100, -80, -150);
  const Vector3d hi(80, 80, 110);
  Eigen::Vector3i dims;
  for (int a = 0; a < 3; ++a) {
    dims[a] = static_cast<int>(std::floor((hi[a] - lo[a]) / options.spacing_mm[a])) + 1;
  }
  const Anatomy anatomy;
  const std::vector<Fiducial> beads = {
      {1, Vector3d(8, -30, 96)},   {2, Vector3d(22, 48, 72)},   {3, Vector3d(-67, -5, -22)},
      {4, Vector3d(62, -44, -26)}, {5, Vector3d(-48, 0, -110)}, {6, Vector3d(30, 38, -62)},
  };
  std::vector<float> hu(static_cast<std::size_t>(dims.x()) * dims.y() * dims.z());
  const double bead_r = options.bead_radius_mm;
  for (int k = 0; k < dims.z(); ++k) {
    for (int j = 0; j < dims.y(); ++j) {
      for (int i = 0; i < dims.x(); ++i) {
        const Vector3d p = lo + Vector3d(i, j, k).cwiseProduct(options.spacing_mm);
        double value = -1000.0;
        const double body = anatomy.Body(p);
        if (body < 0) {
          value = body > -2.0 ? 30.0 : (body > -14.0 ? -90.0 : 45.0);
          if (anatomy.Socket(p) < 0) value = 90.0;  // cartilage and joint space
          const double femur = anatomy.Femur(p);
          const double pelvis = anatomy.Pelvis(p);
          const double bone = std::min(femur, pelvis);
          if (bone < 0) {
            const bool shaft = femur < 0 && p.z() < anatomy.shaft_top.z() - 20;
            const double cortex = shaft ? 5.0 : 2.0;
            if (bone > -cortex) {
              value = 1400.0;
            } else if (femur < 0 && anatomy.Canal(p) < 0) {
              value = 30.0;
            } else {
              value = 300.0 + 120.0 * ValueNoise(p, 3.0, options.seed);
            }
          }
          value += 8.0 * Hash(i, j, k, options.seed + 1);  // image noise
        }
        // Beads: partial volume from 4^3 sub-samples so centroids are exact.
        for (const Fiducial& bead : beads) {
          const double dist = (p - bead.xyz_mm).norm();
          const double reach = bead_r + options.spacing_mm.maxCoeff();
          if (dist > reach) continue;
          int inside = 0;
          for (int s = 0; s < 64; ++s) {
            const Vector3d offset((s & 3) - 1.5, ((s >> 2) & 3) - 1.5, ((s >> 4) & 3) - 1.5);
            const Vector3d q = p + offset.cwiseProduct(options.spacing_mm) / 4.0;
            inside += (q - bead.xyz_mm).norm() < bead_r ? 1 : 0;
          }
          const double fraction = inside / 64.0;
          value = value * (1 - fraction) + options.bead_hu * fraction;
        }
        hu[(static_cast<std::size_t>(k) * dims.y() + j) * dims.x() + i] = static_cast<float>(value);
      }
    }
  }
  // What a hip arthroscopy trainee aims at, on the bone surfaces.
  // The head-neck junction where a cam lesion sits: on the neck's surface
  // (radius 15 mm), anterosuperior (LPS: -y anterior, +z superior).
  const Vector3d neck_dir = (anatomy.neck_end - anatomy.head).normalized();
  const Vector3d anterosuperior = Vector3d(0, -1, 1).normalized();
  const Vector3d off_axis = (anterosuperior - anterosuperior.dot(neck_dir) * neck_dir).normalized();
  std::vector<AnatomicalTarget> targets = {
      {"femoral head centre", anatomy.head},
      {"anterosuperior head-neck junction",
       anatomy.head + anatomy.head_r * neck_dir + 15.0 * off_axis},
      {"greater trochanter tip", anatomy.trochanter + Vector3d(0, 0, 17.0)},
  };
  return Phantom{Volume(dims, options.spacing_mm, Eigen::Matrix3d::Identity(), lo, std::move(hu),
                        "procedural hip phantom"),
                 beads, std::move(targets)};
}

nlohmann::json FiducialsJson(const std::vector<Fiducial>& fiducials) {
  nlohmann::json points = nlohmann::json::array();
  for (const Fiducial& f : fiducials) {
    points.push_back({{"id", f.id}, {"xyz", {f.xyz_mm.x(), f.xyz_mm.y(), f.xyz_mm.z()}}});
  }
  return {{"points", points}};
}

nlohmann::json TargetsJson(const std::vector<AnatomicalTarget>& targets) {
  nlohmann::json list = nlohmann::json::array();
  for (const AnatomicalTarget& t : targets) {
    list.push_back({{"name", t.name}, {"ct", {t.xyz_mm.x(), t.xyz_mm.y(), t.xyz_mm.z()}}});
  }
  return {{"targets", list}};
}

core::Status WritePhantom(const Phantom& phantom, const std::filesystem::path& folder) {
  DicomWriteInfo info;
  info.series_description = "Station hip phantom";
  STATION_RETURN_IF_ERROR(WriteDicomSeries(phantom.volume, folder / "dicom", info));
  STATION_RETURN_IF_ERROR(WriteFileAtomically(folder / "fiducials.json",
                                              FiducialsJson(phantom.fiducials).dump(2) + "\n"));
  return WriteFileAtomically(folder / "targets.json", TargetsJson(phantom.targets).dump(2) + "\n");
}

}  // namespace station::ct
