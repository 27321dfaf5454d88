// Capture-time pairing: the default pairing tolerance.
#include "calib/capture_pairing.h"

namespace station::calib {

int64_t HalfMedianPeriodUs(const std::vector<int64_t>& sorted_t_us) {
  std::vector<double> periods;
  for (size_t i = 1; i < sorted_t_us.size(); ++i) {
    if (sorted_t_us[i] > sorted_t_us[i - 1])
      periods.push_back(static_cast<double>(sorted_t_us[i] - sorted_t_us[i - 1]));
  }
  if (periods.empty()) return 1;
  const auto mid = periods.begin() + static_cast<std::ptrdiff_t>(periods.size() / 2);
  std::nth_element(periods.begin(), mid, periods.end());
  return std::max<int64_t>(1, static_cast<int64_t>(*mid / 2));
}

}  // namespace station::calib
