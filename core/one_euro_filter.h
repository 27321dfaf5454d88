// One-Euro filter (Casiez, Roussel & Vogel, CHI 2012): a first-order low-pass
// whose cutoff rises with speed, so a still tool is steady and a moving one lags
// little. Versions for 3-vectors (tip) and unit quaternions (rotation).
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <optional>

#include "core/result.h"

namespace station::core {

struct OneEuroOptions {
  double min_cutoff_hz = 1.0;  // f_c,min of the paper: cutoff when still
  double beta = 0.02;          // cutoff increase per unit of speed (per mm/s or per rad/s)
  double d_cutoff_hz = 1.0;    // cutoff of the speed estimate itself

  Status Validate() const;
};

// Smoothing factor of an exponential filter with cutoff `cutoff_hz` sampled
// every `dt_s` seconds (Casiez 2012, eq. 4: alpha = 1 / (1 + tau / T_e)).
double OneEuroAlpha(double cutoff_hz, double dt_s);

// Filters a stream of 3-vectors (e.g. the tip in mm). The speed that sets the
// cutoff is the norm of the filtered derivative, so the filter treats every
// direction alike. Not thread-safe.
class OneEuroVectorFilter {
 public:
  explicit OneEuroVectorFilter(OneEuroOptions options = {}) : options_(options) {}

  // Sample `x` taken at `t_s` (seconds, increasing). A sample whose time does not
  // increase is passed through and restarts the filter.
  Eigen::Vector3d Filter(const Eigen::Vector3d& x, double t_s);
  void Reset() { state_.reset(); }

 private:
  struct State {
    Eigen::Vector3d x_hat;
    Eigen::Vector3d dx_hat;
    double t_s;
  };
  OneEuroOptions options_;
  std::optional<State> state_;
};

// Filters unit quaternions: the speed is the angular rate (rad/s) between the
// previous estimate and the new sample, and the low-pass step is a slerp by
// alpha, which is the exponential filter on the rotation manifold.
class OneEuroRotationFilter {
 public:
  explicit OneEuroRotationFilter(OneEuroOptions options = {}) : options_(options) {}

  Eigen::Quaterniond Filter(const Eigen::Quaterniond& q, double t_s);
  void Reset() { state_.reset(); }

 private:
  struct State {
    Eigen::Quaterniond q_hat;
    double rate_hat;  // rad/s
    double t_s;
  };
  OneEuroOptions options_;
  std::optional<State> state_;
};

}  // namespace station::core
