// Tests of metal compositing: ray-cylinder chords against closed forms, the
// projected width against the C-arm's magnification, and the composite
// against a DRR of the same steel cylinder voxelised into a CT.
#include "ct/metal_composite.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numeric>

#include "ct/cpu_drr_renderer.h"

namespace station::ct {
namespace {

constexpr double kMuWater = 0.0205;

MetalCylinder Cylinder(Eigen::Vector3d tip, Eigen::Vector3d axis, double length, double diameter,
                       double mu) {
  return {tip, axis.normalized(), length, diameter, mu};
}

TEST(CylinderChordMm, MatchesClosedForms) {
  const MetalCylinder c = Cylinder({0, 0, 0}, {0, 0, 1}, 50, 4, 1.0);
  // Across the axis through its middle: the diameter, whatever dir's norm.
  EXPECT_NEAR(CylinderChordMm(c, {-100, 0, 25}, {3, 0, 0}), 4.0, 1e-9);
  // Offset h from the axis: 2 sqrt(r^2 - h^2).
  EXPECT_NEAR(CylinderChordMm(c, {-100, 1.5, 25}, {1, 0, 0}), 2 * std::sqrt(4 - 2.25), 1e-9);
  // Along the axis: the length; oblique through both caps' planes: clipped.
  EXPECT_NEAR(CylinderChordMm(c, {0.5, 0, -10}, {0, 0, 1}), 50.0, 1e-9);
  const Eigen::Vector3d oblique = Eigen::Vector3d(1, 0, 1).normalized();
  // Enters the side at x = -2 (z = 23) and leaves at x = 2 (z = 27).
  EXPECT_NEAR(CylinderChordMm(c, Eigen::Vector3d(-2, 0, 23) - 10 * oblique, oblique),
              4 * std::sqrt(2.0), 1e-9);
  // Past the tip end, beside the shaft, and behind the source: no chord.
  EXPECT_EQ(CylinderChordMm(c, {-100, 0, -0.1}, {1, 0, 0}), 0.0);
  EXPECT_EQ(CylinderChordMm(c, {-100, 2.1, 25}, {1, 0, 0}), 0.0);
  EXPECT_EQ(CylinderChordMm(c, {100, 0, 25}, {1, 0, 0}), 0.0);
}

TEST(MaterialMuPerMm, KnowsSteelAndTitanium) {
  ASSERT_TRUE(MaterialMuPerMm("Steel").ok());
  ASSERT_TRUE(MaterialMuPerMm("titanium").ok());
  // Steel attenuates about 47x water at 60 keV, titanium about 16x.
  EXPECT_NEAR(*MaterialMuPerMm("steel") / kMuWater, 47, 3);
  EXPECT_NEAR(*MaterialMuPerMm("titanium") / kMuWater, 16, 1.5);
  const auto bad = MaterialMuPerMm("unobtainium");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.error().message.find("unobtainium"), std::string::npos);
}

TEST(MetalCylinder, RejectsBadArguments) {
  EXPECT_TRUE(Cylinder({0, 0, 0}, {0, 1, 0}, 10, 2, 1).Validate().ok());
  MetalCylinder c = Cylinder({0, 0, 0}, {0, 1, 0}, 10, 2, 1);
  c.axis = {0, 2, 0};
  EXPECT_FALSE(c.Validate().ok());
  EXPECT_FALSE(Cylinder({0, 0, 0}, {0, 1, 0}, 0, 2, 1).Validate().ok());
  EXPECT_FALSE(Cylinder({0, 0, 0}, {0, 1, 0}, 10, -1, 1).Validate().ok());
  EXPECT_FALSE(Cylinder({0, 0, 0}, {0, 1, 0}, 10, 2, 0).Validate().ok());
  EXPECT_FALSE(Cylinder({NAN, 0, 0}, {0, 1, 0}, 10, 2, 1).Validate().ok());
  EXPECT_FALSE((CompositeOptions{.samples_per_side = 0}).Validate().ok());
  EXPECT_FALSE((CompositeOptions{.samples_per_side = 9}).Validate().ok());
}

// Pixels of column `u` the cylinder darkens.
int ShadowRows(const ImageF& added, int u) {
  int rows = 0;
  for (int v = 0; v < added.height; ++v) rows += added.at(u, v) > 0 ? 1 : 0;
  return rows;
}

TEST(AddCylinder, ShadowWidthFollowsMagnification) {
  // AP view; a 3 mm shaft along patient x (image u) at the isocentre and
  // one 150 mm nearer the source: magnification sdd / distance from source.
  const View view = MakeView(CarmGeometry{}, {"ap", "AP", 0, 0}, Eigen::Vector3d::Zero(), 512, 512);
  for (const double towards_source_mm : {0.0, 150.0}) {
    // The source is posterior (+y in LPS) at AP.
    const Eigen::Vector3d tip(-40, towards_source_mm, 0);
    ImageF added(512, 512, 0.0f);
    const int changed = AddCylinder(view, Cylinder(tip, {1, 0, 0}, 80, 3.0, 1.0),
                                    CompositeOptions{.samples_per_side = 1}, added);
    const double magnification = view.sdd_mm / (view.sid_mm - towards_source_mm);
    const double expected_px = 3.0 * magnification / view.pixel_mm;
    EXPECT_NEAR(ShadowRows(added, 256), expected_px, 1.0) << towards_source_mm;
    // Rows per column over the shaft's projected length (pixel centres in
    // a strip: within 1 of its width).
    const double length_px = 80 * magnification / view.pixel_mm;
    EXPECT_NEAR(changed / length_px, expected_px, 1.0) << towards_source_mm;
    // The axis projects between rows 255 and 256 (the image centre), so the
    // nearest rays pass h = 0.5 px (back-projected) from it: chord
    // 2 sqrt(r^2 - h^2) (the ray is ~0.1 degree off the perpendicular).
    const double h_mm = 0.5 * view.pixel_mm / magnification;
    float peak = 0;
    for (int v = 0; v < 512; ++v) peak = std::max(peak, added.at(256, v));
    EXPECT_NEAR(peak, 2 * std::sqrt(1.5 * 1.5 - h_mm * h_mm), 1e-3);
  }
}

TEST(AddCylinder, SubRaysSoftenOnlyTheEdges) {
  const View view = MakeView(CarmGeometry{}, {"ap", "AP", 0, 0}, Eigen::Vector3d::Zero(), 512, 512);
  const MetalCylinder c = Cylinder({-40, 0, 0.3}, Eigen::Vector3d(1, 0, 0.2), 80, 3.0, 0.97);
  ImageF centre(512, 512, 0.0f), sub(512, 512, 0.0f);
  AddCylinder(view, c, {.samples_per_side = 1}, centre);
  AddCylinder(view, c, {.samples_per_side = 4}, sub);
  int edges = 0, partial = 0;
  for (int v = 0; v < 512; ++v) {
    for (int u = 0; u < 512; ++u) {
      const float a = centre.at(u, v), b = sub.at(u, v);
      if (a == b) continue;
      ++edges;
      // An edge pixel's transmission averages full (missed) and blocked
      // sub-rays: strictly between the two.
      partial += (b > 0 && b < 0.97f * 3.0f) ? 1 : 0;
    }
  }
  EXPECT_GT(edges, 100);  // both long sides of an ~80 mm shaft, ~190 px
  EXPECT_EQ(partial, edges);
}

// Average-rank Spearman correlation.
std::vector<double> Ranks(const std::vector<double>& x) {
  std::vector<size_t> order(x.size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](size_t a, size_t b) { return x[a] < x[b]; });
  std::vector<double> rank(x.size());
  for (size_t i = 0; i < order.size();) {
    size_t j = i;
    while (j + 1 < order.size() && x[order[j + 1]] == x[order[i]]) ++j;
    for (size_t k = i; k <= j; ++k) rank[order[k]] = 0.5 * static_cast<double>(i + j);
    i = j + 1;
  }
  return rank;
}

double Spearman(const std::vector<double>& a, const std::vector<double>& b) {
  const std::vector<double> ra = Ranks(a), rb = Ranks(b);
  const double n = static_cast<double>(a.size());
  const double mean = 0.5 * (n - 1);
  double sab = 0, saa = 0, sbb = 0;
  for (size_t i = 0; i < ra.size(); ++i) {
    sab += (ra[i] - mean) * (rb[i] - mean);
    saa += (ra[i] - mean) * (ra[i] - mean);
    sbb += (rb[i] - mean) * (rb[i] - mean);
  }
  return sab / std::sqrt(saa * sbb);
}

// A 60 mm water cube (0.3 mm voxels) with a bone ball, and optionally a
// steel cylinder voxelised into it (partial volume from 4^3 sub-samples in
// surface voxels).
Volume WaterWithBone(const MetalCylinder* steel, double steel_hu) {
  constexpr int n = 200;
  constexpr double spacing = 0.3;
  const Eigen::Vector3d origin = Eigen::Vector3d::Constant(-0.5 * (n - 1) * spacing);
  const auto inside = [&](const Eigen::Vector3d& p) {
    const Eigen::Vector3d w = p - steel->tip_mm;
    const double s = w.dot(steel->axis);
    return s >= 0 && s <= steel->length_mm &&
           (w - s * steel->axis).norm() <= 0.5 * steel->diameter_mm;
  };
  const auto near_surface = [&](const Eigen::Vector3d& p) {
    const Eigen::Vector3d w = p - steel->tip_mm;
    const double s = w.dot(steel->axis);
    const double radial = (w - s * steel->axis).norm() - 0.5 * steel->diameter_mm;
    const double axial = std::max(-s, s - steel->length_mm);
    return std::abs(radial) < spacing || (std::abs(axial) < spacing && radial < spacing);
  };
  std::vector<float> hu(static_cast<size_t>(n) * n * n);
  for (int k = 0; k < n; ++k) {
    for (int j = 0; j < n; ++j) {
      for (int i = 0; i < n; ++i) {
        const Eigen::Vector3d p = origin + spacing * Eigen::Vector3d(i, j, k);
        double value = (p - Eigen::Vector3d(8, -5, 4)).norm() < 14 ? 1200.0 : 0.0;
        if (steel != nullptr) {
          double fraction = inside(p) ? 1.0 : 0.0;
          if (near_surface(p)) {
            int count = 0;
            for (int s = 0; s < 64; ++s) {
              const Eigen::Vector3d o((s & 3) - 1.5, ((s >> 2) & 3) - 1.5, ((s >> 4) & 3) - 1.5);
              count += inside(p + o * spacing / 4.0) ? 1 : 0;
            }
            fraction = count / 64.0;
          }
          value += fraction * (steel_hu - value);
        }
        hu[(static_cast<size_t>(k) * n + j) * n + i] = static_cast<float>(value);
      }
    }
  }
  return Volume(Eigen::Vector3i(n, n, n), Eigen::Vector3d::Constant(spacing),
                Eigen::Matrix3d::Identity(), origin, std::move(hu), "water-bone");
}

// Bilinear sample of an image (clamped to its border).
double Sample(const ImageF& image, double u, double v) {
  u = std::clamp(u, 0.0, image.width - 1.001);
  v = std::clamp(v, 0.0, image.height - 1.001);
  const int u0 = static_cast<int>(u), v0 = static_cast<int>(v);
  const double fu = u - u0, fv = v - v0;
  return (1 - fv) * ((1 - fu) * image.at(u0, v0) + fu * image.at(u0 + 1, v0)) +
         fv * ((1 - fu) * image.at(u0, v0 + 1) + fu * image.at(u0 + 1, v0 + 1));
}

// Width (px) of the shadow across the projected shaft at its middle: the
// span of the added attenuation above `fraction` of its peak on the profile
// perpendicular to the projected axis.
double ShadowWidthPx(const ImageF& added, const View& view, const MetalCylinder& c,
                     double fraction) {
  const Eigen::Vector2d a = *Project(view.P, c.tip_mm + 0.4 * c.length_mm * c.axis);
  const Eigen::Vector2d b = *Project(view.P, c.tip_mm + 0.6 * c.length_mm * c.axis);
  const Eigen::Vector2d mid = 0.5 * (a + b);
  const Eigen::Vector2d normal = Eigen::Vector2d(-(b - a).y(), (b - a).x()).normalized();
  std::vector<double> profile;
  constexpr double kStep = 0.02;
  for (double s = -15; s <= 15; s += kStep) {
    const Eigen::Vector2d p = mid + s * normal;
    profile.push_back(Sample(added, p.x(), p.y()));
  }
  const double peak = *std::max_element(profile.begin(), profile.end());
  const auto above =
      std::count_if(profile.begin(), profile.end(), [&](double x) { return x > fraction * peak; });
  return static_cast<double>(above) * kStep;
}

TEST(CompositeGroundTruth, MatchesDrrOfVoxelisedSteel) {
  DrrOptions drr;
  drr.mu_water_per_mm = kMuWater;
  drr.threads = 2;
  const double mu_steel = *MaterialMuPerMm("steel");
  const double steel_hu = 1000.0 * (mu_steel / kMuWater - 1.0);
  const MetalCylinder steel =
      Cylinder({-5, 3, -8}, Eigen::Vector3d(0.8, 0.25, 0.55), 34, 3.0, mu_steel);
  const Volume ct = WaterWithBone(nullptr, 0);
  const Volume with_steel = WaterWithBone(&steel, steel_hu);
  const View view =
      MakeView(CarmGeometry{}, {"t", "t", 20, 10}, Eigen::Vector3d(4, 0, 2), 512, 512);
  const CpuDrrRenderer renderer;
  const ImageF truth = renderer.LineIntegrals(with_steel, view, drr);
  const ImageF ct_only = renderer.LineIntegrals(ct, view, drr);
  // The voxelised steel displaces water, so the composite adds mu_steel -
  // mu_water along the chord: the same object.
  MetalCylinder displaced = steel;
  displaced.mu_per_mm = mu_steel - kMuWater;
  ImageF composite = ct_only;
  const int changed = AddCylinder(view, displaced, {.samples_per_side = 1}, composite);
  ASSERT_GT(changed, 400);  // ~85 px long, ~7.5 px wide

  std::vector<double> a, b;
  ImageF added_truth(512, 512, 0.0f), added_composite(512, 512, 0.0f);
  for (int v = 0; v < 512; ++v) {
    for (int u = 0; u < 512; ++u) {
      added_truth.at(u, v) = truth.at(u, v) - ct_only.at(u, v);
      added_composite.at(u, v) = composite.at(u, v) - ct_only.at(u, v);
      if (added_composite.at(u, v) <= 0) continue;  // the tool's footprint
      a.push_back(truth.at(u, v));
      b.push_back(composite.at(u, v));
    }
  }
  const double rho = Spearman(a, b);
  RecordProperty("spearman", std::to_string(rho));
  EXPECT_GE(rho, 0.99);
  for (const double fraction : {0.1, 0.5}) {
    const double w_truth = ShadowWidthPx(added_truth, view, steel, fraction);
    const double w_composite = ShadowWidthPx(added_composite, view, steel, fraction);
    std::printf(
        "spearman %.4f over %zu px; shadow width at %.1f of peak: voxelised %.2f px, "
        "composite %.2f px\n",
        rho, a.size(), fraction, w_truth, w_composite);
    EXPECT_NEAR(w_composite, w_truth, 1.0) << "at " << fraction << " of the peak";
    // And the shadow is as wide as the C-arm magnifies a 3 mm shaft (within
    // the FWHM of a round chord profile, sqrt(3)/2 of the full width, to 1 px).
    const Eigen::Vector3d mid = steel.tip_mm + 0.5 * steel.length_mm * steel.axis;
    const double depth_mm = (mid - SourceOf(view.P)).norm();
    const double full_px = 3.0 * view.sdd_mm / depth_mm / view.pixel_mm;
    const double expected = fraction == 0.5 ? std::sqrt(3.0) / 2 * full_px : full_px;
    EXPECT_NEAR(w_composite, expected, 1.0) << "at " << fraction << " of the peak";
  }
}

TEST(CompositeFluoroscopy, MetalIsDarkAndTheRestKeepsItsGreys) {
  DrrOptions drr;
  drr.threads = 2;
  const Volume ct = WaterWithBone(nullptr, 0);
  const View view = MakeView(CarmGeometry{}, {"ap", "AP", 0, 0}, ct, 256, 256);
  const CpuDrrRenderer renderer;
  ViewIntegrals integrals = KeepIntegrals(view, renderer.LineIntegrals(ct, view, drr), drr);
  const Image8 plain = ToFluoroscopy(integrals.line_integrals, drr);
  const MetalCylinder tool = Cylinder({-20, 0, -5}, {1, 0, 0.1}, 40, 2.0, 0.97);
  const Image8 shot = CompositeFluoroscopy(integrals, {tool}, {}, drr);
  // Without the kept image every pixel is mapped: the same shot.
  ViewIntegrals bare = integrals;
  bare.image = {};
  EXPECT_EQ(CompositeFluoroscopy(bare, {tool}, {}, drr).pixels, shot.pixels);
  ImageF added(256, 256, 0.0f);
  AddCylinder(view, tool, {}, added);
  int dark = 0, same = 0, outside = 0;
  for (int v = 0; v < 256; ++v) {
    for (int u = 0; u < 256; ++u) {
      if (added.at(u, v) > 1.0f) dark += shot.at(u, v) < 10 ? 1 : 0;
      if (added.at(u, v) > 0) continue;
      ++outside;
      same += shot.at(u, v) == plain.at(u, v) ? 1 : 0;
    }
  }
  EXPECT_GT(dark, 50);
  EXPECT_EQ(same, outside);  // the CT's own window, not one stretched by metal
}

}  // namespace
}  // namespace station::ct
