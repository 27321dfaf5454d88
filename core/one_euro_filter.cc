// One-Euro filter, after Casiez, Roussel & Vogel (2012), algorithm 1.
#include "core/one_euro_filter.h"

#include <cmath>
#include <string>

namespace station::core {

Status OneEuroOptions::Validate() const {
  if (!(min_cutoff_hz > 0) || !std::isfinite(min_cutoff_hz)) {
    return Fail("one-euro filter: min_cutoff_hz must be > 0, got " + std::to_string(min_cutoff_hz));
  }
  if (!(beta >= 0) || !std::isfinite(beta)) {
    return Fail("one-euro filter: beta must be >= 0, got " + std::to_string(beta));
  }
  if (!(d_cutoff_hz > 0) || !std::isfinite(d_cutoff_hz)) {
    return Fail("one-euro filter: d_cutoff_hz must be > 0, got " + std::to_string(d_cutoff_hz));
  }
  return OkStatus();
}

double OneEuroAlpha(double cutoff_hz, double dt_s) {
  // Eq. (4): tau = 1 / (2 pi f_c), alpha = 1 / (1 + tau / T_e).
  const double tau = 1.0 / (2.0 * M_PI * cutoff_hz);
  return 1.0 / (1.0 + tau / dt_s);
}

Eigen::Vector3d OneEuroVectorFilter::Filter(const Eigen::Vector3d& x, double t_s) {
  if (!state_ || !(t_s > state_->t_s)) {
    state_ = State{x, Eigen::Vector3d::Zero(), t_s};
    return x;
  }
  const double dt = t_s - state_->t_s;
  // Derivative of the signal, low-passed at the fixed d_cutoff (algorithm 1).
  const Eigen::Vector3d dx = (x - state_->x_hat) / dt;
  const double a_d = OneEuroAlpha(options_.d_cutoff_hz, dt);
  state_->dx_hat = a_d * dx + (1.0 - a_d) * state_->dx_hat;
  // Speed-adaptive cutoff, eq. (5): f_c = f_c,min + beta |dx_hat|.
  const double cutoff = options_.min_cutoff_hz + options_.beta * state_->dx_hat.norm();
  const double a = OneEuroAlpha(cutoff, dt);
  state_->x_hat = a * x + (1.0 - a) * state_->x_hat;
  state_->t_s = t_s;
  return state_->x_hat;
}

Eigen::Quaterniond OneEuroRotationFilter::Filter(const Eigen::Quaterniond& q_in, double t_s) {
  const Eigen::Quaterniond q = q_in.normalized();
  if (!state_ || !(t_s > state_->t_s)) {
    state_ = State{q, 0.0, t_s};
    return q;
  }
  const double dt = t_s - state_->t_s;
  const double rate = state_->q_hat.angularDistance(q) / dt;
  const double a_d = OneEuroAlpha(options_.d_cutoff_hz, dt);
  state_->rate_hat = a_d * rate + (1.0 - a_d) * state_->rate_hat;
  const double cutoff = options_.min_cutoff_hz + options_.beta * state_->rate_hat;
  const double a = OneEuroAlpha(cutoff, dt);
  // Eigen's slerp takes the short way round, so q and -q filter alike.
  state_->q_hat = state_->q_hat.slerp(a, q).normalized();
  state_->t_s = t_s;
  return state_->q_hat;
}

}  // namespace station::core
