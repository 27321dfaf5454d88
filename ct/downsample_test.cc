// Tests of DownsampleVolume: block means and geometry against the original
// voxels, and line integrals of a ball against the full-resolution DRR.
#include "ct/downsample.h"

#include <gtest/gtest.h>

#include <cmath>

#include "ct/cpu_drr_renderer.h"

namespace station::ct {
namespace {

// 5 x 4 x 3 voxels, value i + 10 j + 100 k, tilted axes and an offset.
Volume Small() {
  std::vector<float> hu;
  for (int k = 0; k < 3; ++k)
    for (int j = 0; j < 4; ++j)
      for (int i = 0; i < 5; ++i) hu.push_back(static_cast<float>(i + 10 * j + 100 * k));
  const Eigen::Matrix3d direction =
      Eigen::AngleAxisd(0.3, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  return Volume({5, 4, 3}, {0.5, 0.75, 2.0}, direction, {10, -20, 30}, std::move(hu), "small");
}

TEST(DownsampleVolume, AveragesBlocksAndKeepsTheirCentres) {
  const Volume v = Small();
  const Volume d = DownsampleVolume(v, {2, 2, 1});
  ASSERT_EQ(d.dims(), Eigen::Vector3i(3, 2, 3));
  EXPECT_TRUE(d.spacing_mm().isApprox(Eigen::Vector3d(1.0, 1.5, 2.0)));
  for (int c = 0; c < 3; ++c) {
    for (int b = 0; b < 2; ++b) {
      for (int a = 0; a < 3; ++a) {
        // The mean of the block's voxels (air for those past the grid) and
        // of their centres.
        double sum = 0;
        Eigen::Vector3d centre = Eigen::Vector3d::Zero();
        for (int j = 2 * b; j < 2 * b + 2; ++j) {
          for (int i = 2 * a; i < 2 * a + 2; ++i) {
            sum += i < 5 ? v.At(i, j, c) : -1000.0;
            centre += v.PatientFromIndex() * Eigen::Vector3d(i, j, c);
          }
        }
        EXPECT_NEAR(d.At(a, b, c), sum / 4, 1e-3) << a << " " << b << " " << c;
        EXPECT_TRUE((d.PatientFromIndex() * Eigen::Vector3d(a, b, c)).isApprox(centre / 4, 1e-12));
      }
    }
  }
  // Factors of 1 copy the volume.
  EXPECT_EQ(DownsampleVolume(v, {1, 1, 1}).hu(), v.hu());
  EXPECT_THROW(DownsampleVolume(v, {0, 1, 1}), std::exception);
  EXPECT_THROW(DownsampleVolume(v, {1, 9, 1}), std::exception);
}

TEST(DownsampleFactors, BringTheSpacingClosestToTheTarget) {
  const Volume v = Small();  // 0.5 x 0.75 x 2 mm
  EXPECT_EQ(DownsampleFactors(v, 1.6), Eigen::Vector3i(3, 2, 1));
  EXPECT_EQ(DownsampleFactors(v, 0.1), Eigen::Vector3i(1, 1, 1));
  EXPECT_EQ(DownsampleFactors(v, 10.0), Eigen::Vector3i(4, 4, 4));
  EXPECT_EQ(DownsampleFactors(v, 10.0, 8), Eigen::Vector3i(8, 8, 5));
}

// A water ball of radius 20 mm at 0.5 mm, 2x2x2 downsampled: the line
// integrals through it agree with the full volume's to ~1 % of the centre's
// (the box filter moves the surface by a fraction of the coarse voxel).
TEST(DownsampleVolume, KeepsLineIntegrals) {
  const int n = 100;
  const double spacing = 0.5;
  std::vector<float> hu(static_cast<size_t>(n) * n * n);
  const double half = 0.5 * (n - 1) * spacing;
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) {
        const Eigen::Vector3d p =
            spacing * Eigen::Vector3d(i, j, k) - Eigen::Vector3d::Constant(half);
        hu[static_cast<size_t>(i + n * (j + n * k))] = p.norm() < 20.0 ? 0.0f : -1000.0f;
      }
  const Volume full({n, n, n}, Eigen::Vector3d::Constant(spacing), Eigen::Matrix3d::Identity(),
                    Eigen::Vector3d::Constant(-half), std::move(hu), "ball");
  const Volume coarse = DownsampleVolume(full, {2, 2, 2});
  CarmGeometry geometry;
  const View view = MakeView(geometry, {"v", "v", 20, 10}, Eigen::Vector3d::Zero(), 96, 96);
  DrrOptions options;
  options.threads = 2;
  const CpuDrrRenderer renderer;
  const ImageF a = renderer.LineIntegrals(full, view, options);
  const ImageF b = renderer.LineIntegrals(coarse, view, options);
  float peak = 0;
  for (float v : a.pixels) peak = std::max(peak, v);
  ASSERT_GT(peak, 0.5f);  // ~40 mm of water: 0.82
  double worst = 0, sum = 0;
  for (size_t i = 0; i < a.pixels.size(); ++i) {
    const double e = std::abs(a.pixels[i] - b.pixels[i]);
    worst = std::max(worst, e);
    sum += e;
  }
  EXPECT_LT(sum / static_cast<double>(a.pixels.size()), 0.005 * peak);
  EXPECT_LT(worst, 0.08 * peak);  // at the rim, where the path is short and steep
}

}  // namespace
}  // namespace station::ct
