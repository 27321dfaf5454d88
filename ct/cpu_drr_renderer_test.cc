// Tests of the CPU DRR: line integrals against closed forms, bead positions
// against P, a golden image, and the display options.
#include "ct/cpu_drr_renderer.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <functional>

#include "ct/phantom.h"
#include "ct/test_util.h"
#include "ct/volume_io.h"

namespace station::ct {
namespace {

namespace fs = std::filesystem;

constexpr double kMuWater = 0.0205;

// A cube of n^3 voxels of `spacing` centred on the origin, HU from
// `inside_fraction(p, half_voxel)` in [0, 1] times `hu` over air (-1000).
// Voxels near the surface (where the fraction is fractional) get 4^3
// sub-samples so the partial volume is right.
Volume AnalyticVolume(int n, double spacing, double hu,
                      const std::function<bool(const Eigen::Vector3d&)>& inside,
                      const std::function<double(const Eigen::Vector3d&)>& surface_distance) {
  const double half = 0.5 * (n - 1) * spacing;
  const Eigen::Vector3d origin = Eigen::Vector3d::Constant(-half);
  std::vector<float> values(static_cast<std::size_t>(n) * n * n);
  for (int k = 0; k < n; ++k) {
    for (int j = 0; j < n; ++j) {
      for (int i = 0; i < n; ++i) {
        const Eigen::Vector3d p = origin + spacing * Eigen::Vector3d(i, j, k);
        double fraction;
        if (std::abs(surface_distance(p)) > spacing) {
          fraction = inside(p) ? 1.0 : 0.0;
        } else {
          int count = 0;
          for (int s = 0; s < 64; ++s) {
            const Eigen::Vector3d o((s & 3) - 1.5, ((s >> 2) & 3) - 1.5, ((s >> 4) & 3) - 1.5);
            count += inside(p + o * spacing / 4.0) ? 1 : 0;
          }
          fraction = count / 64.0;
        }
        values[(static_cast<std::size_t>(k) * n + j) * n + i] =
            static_cast<float>(-1000.0 + fraction * (hu + 1000.0));
      }
    }
  }
  return Volume(Eigen::Vector3i(n, n, n), Eigen::Vector3d::Constant(spacing),
                Eigen::Matrix3d::Identity(), origin, std::move(values), "analytic");
}

DrrOptions PhysicsOptions() {
  DrrOptions options;
  options.mu_water_per_mm = kMuWater;
  options.threads = 2;
  options.ray_pitch_px = 1;
  return options;
}

// Unit ray direction of pixel (u, v) of P, towards positive depth.
Eigen::Vector3d RayDirection(const View& view, int u, int v) {
  Eigen::Vector3d d = view.P.leftCols<3>().inverse() * Eigen::Vector3d(u, v, 1);
  if (d.dot(view.P.row(2).head<3>().transpose()) < 0) d = -d;
  return d.normalized();
}

TEST(CpuDrrRenderer, EllipsoidLineIntegralsMatchClosedForm) {
  const Eigen::Vector3d c(1.1, -0.7, 0.4);
  const Eigen::Vector3d r(15, 11, 8);
  auto inside = [&](const Eigen::Vector3d& p) {
    return (p - c).cwiseQuotient(r).squaredNorm() < 1;
  };
  auto distance = [&](const Eigen::Vector3d& p) {
    return ((p - c).cwiseQuotient(r).norm() - 1.0) * r.minCoeff();
  };
  const double hu = 1000.0;  // mu = 2 mu_water
  // 0.25 mm voxels: the partial-volume surface, sampled once per voxel
  // plane, costs about +-0.2% of a central chord here (+-0.75% at 0.5 mm).
  const Volume volume = AnalyticVolume(160, 0.25, hu, inside, distance);
  const double mu = kMuWater * (1 + hu / 1000);
  const CpuDrrRenderer renderer;
  int checked = 0;
  for (const ViewSpec& spec :
       {ViewSpec{"ap", "AP", 0, 0}, ViewSpec{"o", "O", 35, 20}, ViewSpec{"l", "L", 90, -10}}) {
    const View view = MakeView(CarmGeometry{}, spec, Eigen::Vector3d::Zero(), 128, 128);
    const ImageF integrals = renderer.LineIntegrals(volume, view, PhysicsOptions());
    const Eigen::Vector3d source = SourceOf(view.P);
    for (int v = 0; v < 128; ++v) {
      for (int u = 0; u < 128; ++u) {
        const Eigen::Vector3d w = RayDirection(view, u, v);
        // Chord of the line s + t w through the ellipsoid: in scaled
        // coordinates |q0 + t qd|^2 = 1, length sqrt(disc) / a.
        const Eigen::Vector3d q0 = (source - c).cwiseQuotient(r);
        const Eigen::Vector3d qd = w.cwiseQuotient(r);
        const double a = qd.squaredNorm();
        const double b = 2 * q0.dot(qd);
        const double cc = q0.squaredNorm() - 1;
        const double impact2 = cc + 1 - b * b / (4 * a);
        if (impact2 > 0.25) continue;  // keep clear of grazing rays
        const double chord = std::sqrt(b * b - 4 * a * cc) / a;
        const double expected = mu * chord;
        EXPECT_NEAR(integrals.at(u, v), expected, 0.005 * expected)
            << spec.id << " pixel " << u << "," << v;
        ++checked;
      }
    }
  }
  EXPECT_GT(checked, 100);
}

TEST(CpuDrrRenderer, CylinderLineIntegralsMatchClosedForm) {
  const Eigen::Vector2d axis(0.5, -0.3);
  const double radius = 12.0;
  const double half_length = 15.0;
  auto inside = [&](const Eigen::Vector3d& p) {
    return (p.head<2>() - axis).norm() < radius && std::abs(p.z()) < half_length;
  };
  auto distance = [&](const Eigen::Vector3d& p) {
    return std::max((p.head<2>() - axis).norm() - radius, std::abs(p.z()) - half_length);
  };
  const double hu = 500.0;
  const Volume volume = AnalyticVolume(160, 0.25, hu, inside, distance);
  const double mu = kMuWater * (1 + hu / 1000);
  const CpuDrrRenderer renderer;
  int checked = 0;
  for (const ViewSpec& spec : {ViewSpec{"ap", "AP", 0, 0}, ViewSpec{"o", "O", -50, 8}}) {
    const View view = MakeView(CarmGeometry{}, spec, Eigen::Vector3d::Zero(), 128, 128);
    const ImageF integrals = renderer.LineIntegrals(volume, view, PhysicsOptions());
    const Eigen::Vector3d source = SourceOf(view.P);
    for (int v = 0; v < 128; ++v) {
      for (int u = 0; u < 128; ++u) {
        const Eigen::Vector3d w = RayDirection(view, u, v);
        // Circle intersection in the xy plane; t is arc length since |w| = 1.
        const Eigen::Vector2d p0 = source.head<2>() - axis;
        const Eigen::Vector2d d = w.head<2>();
        const double a = d.squaredNorm();
        const double b = 2 * p0.dot(d);
        const double cc = p0.squaredNorm() - radius * radius;
        const double disc = b * b - 4 * a * cc;
        if (disc <= 0) continue;
        const double t1 = (-b - std::sqrt(disc)) / (2 * a);
        const double t2 = (-b + std::sqrt(disc)) / (2 * a);
        const double impact = std::sqrt(std::max(0.0, cc + radius * radius - b * b / (4 * a)));
        if (impact > 0.5 * radius) continue;
        if (std::abs(source.z() + t1 * w.z()) > half_length - 2 ||
            std::abs(source.z() + t2 * w.z()) > half_length - 2) {
          continue;  // the ray would cross an end cap
        }
        const double expected = mu * (t2 - t1);
        EXPECT_NEAR(integrals.at(u, v), expected, 0.005 * expected)
            << spec.id << " pixel " << u << "," << v;
        ++checked;
      }
    }
  }
  EXPECT_GT(checked, 100);
}

// Joseph's method written out plainly, in double: every plane of the
// dominant axis, bilinear in the plane over the zero-extended mu volume, no
// clipping, skipping, packets or quantisation.
double ReferenceLineIntegral(const Volume& volume, const View& view, const DrrOptions& options,
                             int u, int v) {
  const Eigen::Affine3d index_from_patient = volume.IndexFromPatient();
  const Eigen::Vector3d s = index_from_patient * SourceOf(view.P);
  const Eigen::Vector3d d = index_from_patient.linear() * RayDirection(view, u, v);
  const Eigen::Vector3i& n = volume.dims();
  auto mu = [&](int i, int j, int k) {
    if (i < 0 || j < 0 || k < 0 || i >= n.x() || j >= n.y() || k >= n.z()) return 0.0;
    const double hu = volume.At(i, j, k);
    return hu < options.air_threshold_hu
               ? 0.0
               : std::max(0.0, options.mu_water_per_mm * (1.0 + hu / 1000.0));
  };
  int k = 0;
  d.cwiseAbs().maxCoeff(&k);
  const int a = (k + 1) % 3;
  const int b = (k + 2) % 3;
  double sum = 0;
  for (int m = 0; m < n[k]; ++m) {
    const double t = (m - s[k]) / d[k];
    if (t < 0) continue;
    const double ca = s[a] + t * d[a];
    const double cb = s[b] + t * d[b];
    const int ia = static_cast<int>(std::floor(ca));
    const int ib = static_cast<int>(std::floor(cb));
    const double wa = ca - ia;
    const double wb = cb - ib;
    double value = 0;
    for (int da = 0; da < 2; ++da) {
      for (int db = 0; db < 2; ++db) {
        int idx[3];
        idx[k] = m;
        idx[a] = ia + da;
        idx[b] = ib + db;
        value += (da ? wa : 1 - wa) * (db ? wb : 1 - wb) * mu(idx[0], idx[1], idx[2]);
      }
    }
    sum += value;
  }
  return sum / std::abs(d[k]);
}

// The packet ray caster (AVX2 where the CPU has it, and the portable scalar
// kernel) against the plain reference: the uint16 mu and float sums cost
// under 1e-4 of the integral plus 2e-5 (the metal voxel, 20000 HU, sets the
// quantisation step: 0.43 / 65535 per mm, 3.3e-6 per mm worst-case rounding), on views whose
// dominant axis changes across the image, with partial packets (odd widths) and rays that miss.
TEST(CpuDrrRenderer, PacketKernelsMatchPlainJoseph) {
  const Eigen::Vector3d c(1.1, -0.7, 0.4);
  const Eigen::Vector3d r(9, 6.5, 5);
  auto inside = [&](const Eigen::Vector3d& p) {
    return (p - c).cwiseQuotient(r).squaredNorm() < 1;
  };
  auto distance = [&](const Eigen::Vector3d& p) {
    return ((p - c).cwiseQuotient(r).norm() - 1.0) * r.minCoeff();
  };
  const Volume smooth = AnalyticVolume(40, 0.5, 600.0, inside, distance);
  std::vector<float> hu = smooth.hu();
  hu[(static_cast<std::size_t>(20) * 40 + 18) * 40 + 21] = 20000.0f;  // a metal voxel
  // Stray tissue in air, on the first x layer of a block (padded index 8):
  // rays whose x floor lies in the block below read it too.
  hu[(static_cast<std::size_t>(36) * 40 + 30) * 40 + 7] = -200.0f;
  const Volume volume(smooth.dims(), smooth.spacing_mm(), smooth.direction(), smooth.origin_mm(),
                      std::move(hu), "analytic+metal");
  const CpuDrrRenderer simd;
  const CpuDrrRenderer scalar(false);
  DrrOptions options = PhysicsOptions();
  int checked = 0;
  CarmGeometry geometry;
  geometry.detector_mm = 40;
  // "x" and "t": the x and y (and z) components of the rays tie at the image
  // centre, so the dominant axis changes across the image.
  for (const ViewSpec& spec :
       {ViewSpec{"ap", "AP", 0, 0}, ViewSpec{"o", "O", 35, 20}, ViewSpec{"l", "L", 90, -10},
        ViewSpec{"x", "X", 45, 0}, ViewSpec{"t", "T", 45, 35.26}}) {
    const View view = MakeView(geometry, spec, Eigen::Vector3d::Zero(), 61, 37);
    const ImageF fast = simd.LineIntegrals(volume, view, options);
    const ImageF portable = scalar.LineIntegrals(volume, view, options);
    for (int v = 0; v < view.height; ++v) {
      for (int u = 0; u < view.width; ++u) {
        const double expected = ReferenceLineIntegral(volume, view, options, u, v);
        EXPECT_NEAR(fast.at(u, v), expected, 2e-5 + 1e-4 * expected)
            << spec.id << " pixel " << u << "," << v;
        EXPECT_NEAR(portable.at(u, v), expected, 2e-5 + 1e-4 * expected)
            << spec.id << " pixel " << u << "," << v;
        checked += expected > 0.05 ? 1 : 0;
      }
    }
  }
  EXPECT_GT(checked, 1000);
}

TEST(CpuDrrRenderer, MetalBeadsAppearWithinOnePixelOfPx) {
  const std::vector<Eigen::Vector3d> beads = {
      {0, 0, 0}, {12, -8, 5}, {-15, 10, -12}, {8, 14, -18}, {-10, -16, 15}};
  const double bead_r = 1.5;
  auto block = [](const Eigen::Vector3d& p) { return p.cwiseAbs().maxCoeff() < 25; };
  auto with_beads = [&](const Eigen::Vector3d& p) {
    for (const auto& b : beads) {
      if ((p - b).norm() < bead_r) return true;
    }
    return false;
  };
  auto bead_distance = [&](const Eigen::Vector3d& p) {
    double d = 1e9;
    for (const auto& b : beads) d = std::min(d, (p - b).norm() - bead_r);
    return d;
  };
  // Tissue block (0 HU) plus steel beads (8000 HU), against the block alone.
  const Volume tissue = AnalyticVolume(
      120, 0.5, 0.0, block, [](const Eigen::Vector3d& p) { return p.cwiseAbs().maxCoeff() - 25; });
  std::vector<float> hu = tissue.hu();
  const Volume bead_only = AnalyticVolume(120, 0.5, 8000.0, with_beads, bead_distance);
  for (std::size_t n = 0; n < hu.size(); ++n) {
    const double fraction = (bead_only.hu()[n] + 1000.0) / 9000.0;
    hu[n] = static_cast<float>(hu[n] * (1 - fraction) + 8000.0 * fraction);
  }
  const Volume with = Volume(tissue.dims(), tissue.spacing_mm(), tissue.direction(),
                             tissue.origin_mm(), std::move(hu), "beads");
  DrrOptions options = PhysicsOptions();
  options.auto_window = false;
  options.window_low = 0;
  options.window_high = 3;
  options.collimator = false;
  const CpuDrrRenderer renderer;
  for (const ViewSpec& spec : {ViewSpec{"ap", "AP", 0, 0}, ViewSpec{"o", "O", 30, 15}}) {
    const View view = MakeView(CarmGeometry{}, spec, Eigen::Vector3d(0.3, -0.2, 0.1), 256, 256);
    const Image8 plain = renderer.Render(tissue, view, options);
    const Image8 image = renderer.Render(with, view, options);
    // Dark spots: connected pixels at least 3 levels darker than without beads.
    std::vector<int> label(plain.pixels.size(), 0);
    std::vector<Eigen::Vector3d> spots;  // (sum w u, sum w v, sum w)
    for (int v = 0; v < 256; ++v) {
      for (int u = 0; u < 256; ++u) {
        auto dark = [&](int x, int y) { return plain.at(x, y) - image.at(x, y); };
        if (dark(u, v) < 3 || label[static_cast<std::size_t>(v * 256 + u)] != 0) continue;
        spots.emplace_back(0, 0, 0);
        std::vector<std::pair<int, int>> stack = {{u, v}};
        label[static_cast<std::size_t>(v * 256 + u)] = static_cast<int>(spots.size());
        while (!stack.empty()) {
          const auto [x, y] = stack.back();
          stack.pop_back();
          const double w = dark(x, y);
          spots.back() += Eigen::Vector3d(w * x, w * y, w);
          for (const auto& [dx, dy] : {std::pair{1, 0}, {-1, 0}, {0, 1}, {0, -1}}) {
            const int nx = x + dx, ny = y + dy;
            if (nx < 0 || ny < 0 || nx >= 256 || ny >= 256) continue;
            auto& l = label[static_cast<std::size_t>(ny * 256 + nx)];
            if (l == 0 && dark(nx, ny) >= 3) {
              l = static_cast<int>(spots.size());
              stack.emplace_back(nx, ny);
            }
          }
        }
      }
    }
    ASSERT_EQ(spots.size(), beads.size()) << spec.id;
    for (const auto& bead : beads) {
      const Eigen::Vector2d expected = *Project(view.P, bead);
      double best = 1e9;
      for (const auto& s : spots) best = std::min(best, (s.head<2>() / s.z() - expected).norm());
      EXPECT_LT(best, 1.0) << spec.id << " bead at " << bead.transpose();
    }
  }
}

TEST(CpuDrrRenderer, MatchesGoldenPhantomImage) {
  PhantomOptions phantom_options;
  phantom_options.spacing_mm = Eigen::Vector3d(3, 3, 3);
  const Phantom phantom = MakeHipPhantom(phantom_options);
  const View view =
      MakeView(CarmGeometry{}, ViewSpec{"ap", "AP", 0, 0}, Eigen::Vector3d(0, 0, -20), 96, 96);
  const CpuDrrRenderer renderer;
  DrrOptions options;
  options.ray_pitch_px = 1;
  options.auto_window = false;
  options.window_low = 0.5;
  options.window_high = 7.0;
  const Image8 image = renderer.Render(phantom.volume, view, options);
  const fs::path golden_path = testing::SourceDir() / "ct/testdata/drr_hip_phantom_ap_96.pgm";
  if (std::getenv("STATION_UPDATE_GOLDEN") != nullptr) {
    ASSERT_TRUE(WriteFileAtomically(golden_path, EncodePgm(image)).ok());
    GTEST_SKIP() << "wrote " << golden_path;
  }
  auto golden = ReadPgm(golden_path);
  ASSERT_TRUE(golden.ok()) << golden.error().message
                           << " (regenerate with STATION_UPDATE_GOLDEN=1)";
  ASSERT_EQ(golden->width, 96);
  ASSERT_EQ(golden->height, 96);
  double sum = 0;
  int worst = 0;
  for (std::size_t n = 0; n < image.pixels.size(); ++n) {
    const int diff = std::abs(int{image.pixels[n]} - int{golden->pixels[n]});
    sum += diff;
    worst = std::max(worst, diff);
  }
  EXPECT_LT(sum / static_cast<double>(image.pixels.size()), 1.0);
  EXPECT_LE(worst, 12);
}

TEST(CpuDrrRenderer, FluoroscopyLookAndOptions) {
  auto inside = [](const Eigen::Vector3d& p) { return p.norm() < 10; };
  auto distance = [](const Eigen::Vector3d& p) { return p.norm() - 10; };
  const Volume sphere = AnalyticVolume(48, 0.5, 1200.0, inside, distance);
  const View view =
      MakeView(CarmGeometry{}, ViewSpec{"ap", "AP", 0, 0}, Eigen::Vector3d::Zero(), 64, 64);
  const CpuDrrRenderer renderer;
  DrrOptions options;
  options.threads = 1;
  const Image8 one = renderer.Render(sphere, view, options);
  options.threads = 2;
  const Image8 two = renderer.Render(sphere, view, options);
  EXPECT_EQ(one.pixels, two.pixels);
  // Bone dark on a bright background; the collimator blackens the corners.
  EXPECT_LT(one.at(32, 32), 40);
  EXPECT_GT(one.at(32, 5), 240);
  EXPECT_EQ(one.at(0, 0), 0);
  options.collimator = false;
  EXPECT_GT(renderer.Render(sphere, view, options).at(0, 0), 240);
  // Noise is seeded: same seed, same image; another seed differs.
  options.noise_photons = 2000;
  const Image8 a = renderer.Render(sphere, view, options);
  const Image8 b = renderer.Render(sphere, view, options);
  options.noise_seed = 2;
  const Image8 c = renderer.Render(sphere, view, options);
  EXPECT_EQ(a.pixels, b.pixels);
  EXPECT_NE(a.pixels, c.pixels);
}

TEST(CpuDrrRenderer, CoarseRayPitchInterpolatesTheExactImage) {
  auto inside = [](const Eigen::Vector3d& p) { return (p - Eigen::Vector3d(2, 1, 0)).norm() < 12; };
  auto distance = [](const Eigen::Vector3d& p) {
    return (p - Eigen::Vector3d(2, 1, 0)).norm() - 12;
  };
  const Volume sphere = AnalyticVolume(64, 0.5, 800.0, inside, distance);
  const View view =
      MakeView(CarmGeometry{}, ViewSpec{"o", "O", 20, 10}, Eigen::Vector3d::Zero(), 101, 77);
  const CpuDrrRenderer renderer;
  const DrrOptions options;
  const ImageF exact = renderer.LineIntegrals(sphere, view, options);
  const ImageF coarse = renderer.LineIntegralsAtPitch(sphere, view, options, 3);
  ASSERT_EQ(coarse.width, 101);
  ASSERT_EQ(coarse.height, 77);
  // Node pixels are cast exactly; the last row and column are nodes too.
  EXPECT_FLOAT_EQ(coarse.at(48, 39), exact.at(48, 39));
  EXPECT_FLOAT_EQ(coarse.at(100, 76), exact.at(100, 76));
  double diff = 0;
  for (std::size_t n = 0; n < exact.pixels.size(); ++n) {
    diff += std::abs(exact.pixels[n] - coarse.pixels[n]);
  }
  EXPECT_LT(diff / static_cast<double>(exact.pixels.size()), 0.01);
  // Auto pitch follows the projected voxel size: 0.5 mm voxels on 300/512 mm
  // pixels (x1.457 magnification) span 1.24 px, so 1; 3 mm voxels give the
  // cap of 4.
  const View big =
      MakeView(CarmGeometry{}, ViewSpec{"ap", "AP", 0, 0}, Eigen::Vector3d::Zero(), 512, 512);
  EXPECT_EQ(RayPitchPx(sphere, big, options), 1);
  const Volume coarse_ct(Eigen::Vector3i(4, 4, 4), Eigen::Vector3d(3, 3, 3),
                         Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero(),
                         std::vector<float>(64, 0.0f), "coarse");
  EXPECT_EQ(RayPitchPx(coarse_ct, big, options), 4);
}

TEST(DrrOptions, ValidateRejectsBadValues) {
  EXPECT_TRUE(DrrOptions{}.Validate().ok());
  DrrOptions o;
  o.mu_water_per_mm = 0;
  EXPECT_FALSE(o.Validate().ok());
  o = {};
  o.auto_window = false;
  o.window_low = 5;
  o.window_high = 5;
  EXPECT_FALSE(o.Validate().ok());
  o = {};
  o.noise_photons = -1;
  EXPECT_FALSE(o.Validate().ok());
  o = {};
  o.threads = -2;
  EXPECT_FALSE(o.Validate().ok());
  o = {};
  o.gamma = 0;
  EXPECT_FALSE(o.Validate().ok());
  o = {};
  o.ray_pitch_px = -1;
  EXPECT_FALSE(o.Validate().ok());
}

}  // namespace
}  // namespace station::ct
