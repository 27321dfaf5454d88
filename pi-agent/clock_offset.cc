// Minimum-delay filter over server pings, with a round-trip correction.
#include "pi-agent/clock_offset.h"

#include <algorithm>

namespace station::agent {

void ClockOffsetEstimator::AddPing(int64_t server_us, int64_t local_receive_us) {
  offsets_.push_back(server_us - local_receive_us);
  if (offsets_.size() > window_) offsets_.pop_front();
}

void ClockOffsetEstimator::AddRoundTrip(int64_t rtt_us) {
  if (rtt_us < 0) return;
  rtts_.push_back(rtt_us);
  if (rtts_.size() > window_) rtts_.pop_front();
}

std::optional<int64_t> ClockOffsetEstimator::OffsetUs() const {
  if (offsets_.empty()) return std::nullopt;
  const int64_t best = *std::max_element(offsets_.begin(), offsets_.end());
  const auto rtt = MinRoundTripUs();
  return best + (rtt ? *rtt / 2 : 0);
}

std::optional<int64_t> ClockOffsetEstimator::MinRoundTripUs() const {
  if (rtts_.empty()) return std::nullopt;
  return *std::min_element(rtts_.begin(), rtts_.end());
}

void ClockOffsetEstimator::Reset() {
  offsets_.clear();
  rtts_.clear();
}

}  // namespace station::agent
