// Paired-point registration with Fitzpatrick's error predictions.
#include "calib/point_registration.h"

#include <algorithm>
#include <utility>

#include "core/registration.h"

namespace station::calib {

core::Result<PointRegistrationResult> RegisterPointSets(const core::PointSet& ct_points,
                                                        const core::PointSet& world_points) {
  for (const auto& [id, p] : ct_points.points) {
    if (!world_points.points.count(id)) {
      return core::Fail("point id " + std::to_string(id) +
                        " is in the CT points but not in the world points");
    }
  }
  for (const auto& [id, p] : world_points.points) {
    if (!ct_points.points.count(id)) {
      return core::Fail("point id " + std::to_string(id) +
                        " is in the world points but not in the CT points");
    }
  }
  std::vector<core::PairedPoint> pairs;
  std::vector<Eigen::Vector3d> fiducials_ct;
  for (const auto& [id, ct] : ct_points.points) {
    pairs.push_back({id, ct, world_points.points.at(id)});
    fiducials_ct.push_back(ct);
  }
  auto reg = core::RegisterPairedPoints(pairs);
  if (!reg.ok()) return reg.error();

  PointRegistrationResult out;
  out.registration = std::move(reg).value();
  // FLE from the observed FRE: the same FLE then predicts TRE anywhere.
  out.fle_estimate_mm = core::EstimateFleFromFre(out.registration.fre_mm, pairs.size());
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  for (const auto& f : fiducials_ct) centroid += f;
  centroid /= static_cast<double>(fiducials_ct.size());
  out.predicted_tre_centroid_mm = core::PredictedTreMm(fiducials_ct, out.fle_estimate_mm, centroid);
  for (const auto& f : fiducials_ct) {
    out.predicted_tre_max_mm = std::max(out.predicted_tre_max_mm,
                                        core::PredictedTreMm(fiducials_ct, out.fle_estimate_mm, f));
  }
  return out;
}

}  // namespace station::calib
