// Box-filter downsampling of a CT volume.
#include "ct/downsample.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "core/check.h"

namespace station::ct {

Volume DownsampleVolume(const Volume& volume, const Eigen::Vector3i& factors) {
  STATION_CHECK(factors.minCoeff() >= 1 && factors.maxCoeff() <= 8,
                "DownsampleVolume: factors must be 1..8");
  const Eigen::Vector3i& n = volume.dims();
  const Eigen::Vector3i m = (n + factors - Eigen::Vector3i::Ones()).cwiseQuotient(factors);
  const std::size_t mx = static_cast<std::size_t>(m.x());
  const std::size_t mxy = mx * static_cast<std::size_t>(m.y());
  // Sums of each block (missing voxels of partial blocks added as air at
  // the end), accumulated in one pass over the source rows.
  std::vector<float> sum(mxy * static_cast<std::size_t>(m.z()), 0.0f);
  const std::vector<float>& hu = volume.hu();
  for (int k = 0; k < n.z(); ++k) {
    for (int j = 0; j < n.y(); ++j) {
      const float* src = hu.data() + (static_cast<std::size_t>(k) * n.y() + j) * n.x();
      float* dst = sum.data() + static_cast<std::size_t>(k / factors.z()) * mxy +
                   static_cast<std::size_t>(j / factors.y()) * mx;
      for (int i = 0; i < n.x(); ++i) dst[i / factors.x()] += src[i];
    }
  }
  const float count = static_cast<float>(factors.prod());
  std::vector<float> out(sum.size());
  for (int c = 0; c < m.z(); ++c) {
    const int dz = std::min(factors.z(), n.z() - c * factors.z());
    for (int b = 0; b < m.y(); ++b) {
      const int dy = std::min(factors.y(), n.y() - b * factors.y());
      for (int a = 0; a < m.x(); ++a) {
        const int dx = std::min(factors.x(), n.x() - a * factors.x());
        const std::size_t at = static_cast<std::size_t>(c) * mxy + b * mx + a;
        const float missing = count - static_cast<float>(dx * dy * dz);
        out[at] = (sum[at] - 1000.0f * missing) / count;
      }
    }
  }
  const Eigen::Vector3d f = factors.cast<double>();
  const Eigen::Vector3d first_centre =
      volume.PatientFromIndex() * (0.5 * (f - Eigen::Vector3d::Ones()));
  return Volume(m, volume.spacing_mm().cwiseProduct(f), volume.direction(), first_centre,
                std::move(out), volume.source() + " (downsampled)");
}

Eigen::Vector3i DownsampleFactors(const Volume& volume, double target_mm, int max_factor) {
  Eigen::Vector3i factors;
  for (int a = 0; a < 3; ++a) {
    const double ratio = target_mm / volume.spacing_mm()[a];
    factors[a] = std::clamp(static_cast<int>(std::lround(ratio)), 1, std::max(1, max_factor));
  }
  return factors;
}

}  // namespace station::ct
