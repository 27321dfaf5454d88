// Paired-point registration of CT fiducials to their tracked world
// positions, with fiducial and target registration error estimates.
#pragma once

#include <Eigen/Core>
#include <optional>
#include <vector>

#include "core/result.h"
#include "core/rigid_transform.h"

namespace station::core {

struct PairedPoint {
  int id = 0;
  Eigen::Vector3d ct;     // CT patient coordinates (LPS mm)
  Eigen::Vector3d world;  // world coordinates (mm)
};

// One fiducial of a registration and its residual |ct_from_world * world - ct|.
struct RegistrationPoint {
  int id = 0;
  Eigen::Vector3d ct;
  Eigen::Vector3d world;
  double error_mm = 0.0;
};

// A CT-to-world registration: what registration.json holds (its codec is
// ParseRegistration / EncodeRegistration in core/files.h).
struct Registration {
  RigidTransform ct_from_world;
  double fre_mm = 0.0;  // RMS fiducial registration error
  std::vector<RegistrationPoint> points;
  // Extension: solved with a reference tool on the phantom (dynamic
  // reference frame), the CT relative to that tool; ct_from_world is then
  // the placement at the solve, and the live one follows the reference.
  std::optional<RigidTransform> ct_from_reference;
};

// Least-squares rigid registration of world onto CT (Arun/Umeyama). Needs
// >= 3 non-collinear pairs with unique ids; the points keep the input order.
Result<Registration> RegisterPairedPoints(const std::vector<PairedPoint>& points);

// Fitzpatrick, West & Maurer (1998), eq. (46): expected TRE at `target` (in
// the fixed frame) for fiducials `fiducials` (fixed frame) and fiducial
// localisation error `fle_mm` (RMS):
//   TRE^2(r) = FLE^2 / N * (1 + 1/3 * sum_k d_k^2 / f_k^2)
// where d_k is the target's distance from principal axis k of the fiducial
// configuration and f_k the RMS fiducial distance from that axis.
double PredictedTreMm(const std::vector<Eigen::Vector3d>& fiducials, double fle_mm,
                      const Eigen::Vector3d& target);

// FLE estimated from an observed FRE: <FRE^2> = (1 - 2/N) FLE^2 (same paper,
// eq. (10)). Needs N >= 3.
double EstimateFleFromFre(double fre_mm, size_t n);

}  // namespace station::core
