// Shared GoogleTest helpers: Eigen closeness and pose closeness, and a seeded
// trial loop that prints the seed of a failing trial.
#pragma once

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/Core>

#include "core/rigid_transform.h"

namespace station::testing {

// EXPECT_THAT(a, EigenNear(b, 1e-9)): max |a - b| <= tol.
MATCHER_P2(EigenNear, expected, tolerance, "") {
  if (arg.rows() != expected.rows() || arg.cols() != expected.cols()) {
    *result_listener << "shape differs";
    return false;
  }
  const double err = (arg - expected).cwiseAbs().maxCoeff();
  *result_listener << "max abs difference " << err;
  return err <= tolerance;
}

// EXPECT_THAT(a, PoseNear(b, rot_deg, trans_mm)).
MATCHER_P3(PoseNear, expected, rot_deg, trans_mm, "") {
  const double angle = core::RotationAngleDeg(arg.rotation, expected.rotation);
  const double dist = (arg.translation - expected.translation).norm();
  *result_listener << "rotation differs by " << angle << " deg, translation by " << dist << " mm";
  return angle <= rot_deg && dist <= trans_mm;
}

}  // namespace station::testing

// SCOPED_TRACE for seeded property tests: failures print the trial's seed.
#define STATION_TRIAL_SEED(seed) SCOPED_TRACE(::testing::Message() << "seed " << (seed))
