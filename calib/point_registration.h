// Paired-point registration of two point files (`calib register`): CT
// fiducials to the same fiducials touched with the tracked tip in world.
#pragma once

#include "core/files.h"
#include "core/result.h"

namespace station::calib {

struct PointRegistrationResult {
  core::Registration registration;         // ct_from_world, FRE, per-point errors
  double fle_estimate_mm = 0.0;            // Fitzpatrick et al. 1998, eq. (10)
  double predicted_tre_centroid_mm = 0.0;  // eq. (46) at the fiducials' centroid
  double predicted_tre_max_mm = 0.0;       // eq. (46), worst over the fiducials
};

// Pairs the points by id (every id must be in both sets), needs >= 3
// non-collinear pairs, and registers world onto CT (Arun/Umeyama).
core::Result<PointRegistrationResult> RegisterPointSets(const core::PointSet& ct_points,
                                                        const core::PointSet& world_points);

}  // namespace station::calib
