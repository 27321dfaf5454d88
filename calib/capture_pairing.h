// Capture-time pairing shared by the wand and pivot calibrations: agents
// capture free-running (clocks corrected by ping), so frames of different
// cameras closer than half a frame period are one capture instant.
#pragma once

#include <algorithm>
#include <cstdint>
#include <cstdlib>
#include <iterator>
#include <vector>

namespace station::calib {

// Half the median interval between successive distinct times of
// `sorted_t_us` (ascending), at least 1 us; 1 when there is no interval.
int64_t HalfMedianPeriodUs(const std::vector<int64_t>& sorted_t_us);

// The element of `sorted` (ascending in `time_of(element)`, us) nearest to
// `t_us`, or nullptr when none lies within `tolerance_us`. Of two equally
// near, the later.
template <typename T, typename TimeOf>
const T* NearestInTime(const std::vector<T>& sorted, int64_t t_us, int64_t tolerance_us,
                       TimeOf time_of) {
  auto it = std::lower_bound(sorted.begin(), sorted.end(), t_us,
                             [&](const T& x, int64_t t) { return time_of(x) < t; });
  const T* best = it != sorted.end() ? &*it : nullptr;
  if (it != sorted.begin() &&
      (!best || std::llabs(time_of(*std::prev(it)) - t_us) < std::llabs(time_of(*best) - t_us))) {
    best = &*std::prev(it);
  }
  if (best && std::llabs(time_of(*best) - t_us) <= tolerance_us) return best;
  return nullptr;
}

}  // namespace station::calib
