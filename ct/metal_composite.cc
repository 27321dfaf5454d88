// Tool cylinders composited into a view's line integrals: exact ray-cylinder
// chords in the view's perspective geometry.
#include "ct/metal_composite.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cctype>
#include <cmath>
#include <limits>

#include "core/check.h"

namespace station::ct {

using core::Fail;

namespace {

std::string Lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}

// The pixels whose rays may cross the cylinder: per image row, a span of
// columns. The cylinder is the convex hull of its two end discs, so its
// projection is the convex hull of the discs' projected rims (sampled: the
// margin covers the chords between samples, the sub-rays and the edge ring).
struct Footprint {
  int v0 = 0, v1 = -1;                     // rows, inclusive; empty when v1 < v0
  std::vector<std::pair<int, int>> spans;  // per row from v0: columns, inclusive
  int u_min = 0, u_max = -1;               // union of the spans
};

constexpr double kMarginPx = 2.5;

// Andrew's monotone chain; counter-clockwise, no repeated end point.
std::vector<Eigen::Vector2d> ConvexHull(std::vector<Eigen::Vector2d> p) {
  std::sort(p.begin(), p.end(), [](const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
    return a.x() < b.x() || (a.x() == b.x() && a.y() < b.y());
  });
  const auto cross = [](const Eigen::Vector2d& o, const Eigen::Vector2d& a,
                        const Eigen::Vector2d& b) {
    return (a.x() - o.x()) * (b.y() - o.y()) - (a.y() - o.y()) * (b.x() - o.x());
  };
  std::vector<Eigen::Vector2d> hull(2 * p.size());
  size_t k = 0;
  for (size_t i = 0; i < p.size(); ++i) {
    while (k >= 2 && cross(hull[k - 2], hull[k - 1], p[i]) <= 0) --k;
    hull[k++] = p[i];
  }
  for (size_t i = p.size() - 1, t = k + 1; i > 0; --i) {
    while (k >= t && cross(hull[k - 2], hull[k - 1], p[i - 1]) <= 0) --k;
    hull[k++] = p[i - 1];
  }
  hull.resize(k > 1 ? k - 1 : k);
  return hull;
}

// Rows and spans of the whole image (a footprint that reaches behind the
// source is unbounded).
Footprint WholeImage(const View& view) {
  Footprint f{0, view.height - 1, {}, 0, view.width - 1};
  f.spans.assign(static_cast<size_t>(view.height), {0, view.width - 1});
  return f;
}

// Columns of `hull` (with the margin) on row v, clamped to the image.
std::pair<int, int> RowSpan(const std::vector<Eigen::Vector2d>& hull, double v, int width) {
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (size_t i = 0; i < hull.size(); ++i) {
    // This edge clipped to the row's band [v - margin, v + margin].
    const Eigen::Vector2d& a = hull[i];
    const Eigen::Vector2d& b = hull[(i + 1) % hull.size()];
    const double c0 = std::max(std::min(a.y(), b.y()), v - kMarginPx);
    const double c1 = std::min(std::max(a.y(), b.y()), v + kMarginPx);
    if (c0 > c1) continue;
    if (a.y() == b.y()) {
      lo = std::min({lo, a.x(), b.x()});
      hi = std::max({hi, a.x(), b.x()});
      continue;
    }
    for (const double y : {c0, c1}) {
      const double x = a.x() + (b.x() - a.x()) * (y - a.y()) / (b.y() - a.y());
      lo = std::min(lo, x);
      hi = std::max(hi, x);
    }
  }
  if (lo > hi) return {0, -1};
  return {static_cast<int>(std::clamp(std::floor(lo - kMarginPx), 0.0, width * 1.0)),
          static_cast<int>(std::clamp(std::ceil(hi + kMarginPx), -1.0, width - 1.0))};
}

Footprint FootprintOf(const View& view, const MetalCylinder& c) {
  const Eigen::Vector3d e1 = c.axis.unitOrthogonal();
  const Eigen::Vector3d e2 = c.axis.cross(e1);
  const double r = 0.5 * c.diameter_mm;
  constexpr int kRim = 48;
  std::vector<Eigen::Vector2d> rim;
  for (int end = 0; end < 2; ++end) {
    const Eigen::Vector3d centre = c.tip_mm + (end ? c.length_mm : 0.0) * c.axis;
    for (int k = 0; k < kRim; ++k) {
      const double a = 2.0 * M_PI * k / kRim;
      const Eigen::Vector3d p = centre + r * (std::cos(a) * e1 + std::sin(a) * e2);
      const Eigen::Vector3d h = view.P * p.homogeneous();
      if (!(h.z() > 1e-6)) return WholeImage(view);
      rim.emplace_back(h.x() / h.z(), h.y() / h.z());
    }
  }
  const std::vector<Eigen::Vector2d> hull = ConvexHull(std::move(rim));
  double y_min = std::numeric_limits<double>::infinity(), y_max = -y_min;
  for (const auto& p : hull) {
    y_min = std::min(y_min, p.y());
    y_max = std::max(y_max, p.y());
  }
  Footprint f;
  f.v0 = static_cast<int>(std::clamp(std::floor(y_min - kMarginPx), 0.0, view.height * 1.0));
  f.v1 = static_cast<int>(std::clamp(std::ceil(y_max + kMarginPx), -1.0, view.height - 1.0));
  f.u_min = view.width;
  for (int v = f.v0; v <= f.v1; ++v) {
    f.spans.push_back(RowSpan(hull, v, view.width));
    if (f.spans.back().first > f.spans.back().second) continue;
    f.u_min = std::min(f.u_min, f.spans.back().first);
    f.u_max = std::max(f.u_max, f.spans.back().second);
  }
  if (f.u_max < f.u_min) f.v1 = f.v0 - 1;
  return f;
}

// Rays of a view: pixel (u, v) -> direction base + u du + v dv from source.
// P's third row gives every pixel depth 1 along the ray, so the direction
// already points away from the source.
struct ViewRays {
  explicit ViewRays(const View& view) {
    const Eigen::Matrix3d m_inv = view.P.leftCols<3>().inverse();
    source = SourceOf(view.P);
    base = m_inv.col(2);
    du = m_inv.col(0);
    dv = m_inv.col(1);
  }
  Eigen::Vector3d Dir(double u, double v) const { return base + u * du + v * dv; }
  Eigen::Vector3d source, base, du, dv;
};

// Added line integral of a pixel on the footprint's edge: n x n sub-rays,
// transmissions averaged (a detector pixel counts photons, not L).
double EdgeIntegral(const ViewRays& rays, const MetalCylinder& c, int n, int u, int v) {
  double transmission = 0.0;
  for (int j = 0; j < n; ++j) {
    for (int i = 0; i < n; ++i) {
      const double su = u + (i + 0.5) / n - 0.5;
      const double sv = v + (j + 0.5) / n - 0.5;
      transmission += std::exp(-c.mu_per_mm * CylinderChordMm(c, rays.source, rays.Dir(su, sv)));
    }
  }
  return -std::log(transmission / (n * n));
}

}  // namespace

core::Result<double> MaterialMuPerMm(const std::string& material) {
  // mu = (mu/rho) rho, mu/rho at 60 keV (the DRR's water value, 0.0205/mm,
  // is water at ~60 keV) from NIST XCOM / NISTIR 5632 (Hubbell & Seltzer):
  // iron 1.205 cm^2/g; stainless steel (AISI 316: Fe with 17 % Cr, 12 % Ni,
  // 2.5 % Mo) about 1.21 cm^2/g at 8.0 g/cm^3 -> 9.7 /cm; titanium about
  // 0.73 cm^2/g at 4.51 g/cm^3 -> 3.3 /cm.
  const std::string m = Lower(material);
  if (m == "steel" || m == "stainless" || m == "stainless steel") return 0.97;
  if (m == "titanium") return 0.33;
  return Fail("unknown tool material '" + material + "' (known: steel, titanium)");
}

core::Status MetalCylinder::Validate() const {
  if (!tip_mm.allFinite() || !axis.allFinite() || std::abs(axis.norm() - 1.0) > 1e-6) {
    return Fail("metal cylinder: tip must be finite and the axis a unit vector");
  }
  if (!(length_mm > 0) || !(diameter_mm > 0) || !std::isfinite(length_mm) ||
      !std::isfinite(diameter_mm)) {
    return Fail("metal cylinder: length and diameter must be positive");
  }
  if (!(mu_per_mm > 0) || !std::isfinite(mu_per_mm)) {
    return Fail("metal cylinder: mu must be positive");
  }
  return core::OkStatus();
}

core::Status CompositeOptions::Validate() const {
  if (samples_per_side < 1 || samples_per_side > 8) {
    return Fail("composite options: samples_per_side must be 1..8");
  }
  return core::OkStatus();
}

double CylinderChordMm(const MetalCylinder& c, const Eigen::Vector3d& source,
                       const Eigen::Vector3d& dir) {
  // Points source + t dir: axial coordinate s(t) = wa + t da must lie in
  // [0, length] (the end planes) and the radial offset wp + t dp within r.
  const Eigen::Vector3d w = source - c.tip_mm;
  const double wa = w.dot(c.axis);
  const double da = dir.dot(c.axis);
  double t0 = 0.0;
  double t1 = std::numeric_limits<double>::infinity();
  if (std::abs(da) < 1e-12) {
    if (wa < 0 || wa > c.length_mm) return 0.0;
  } else {
    double ta = -wa / da;
    double tb = (c.length_mm - wa) / da;
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
  }
  const Eigen::Vector3d wp = w - wa * c.axis;
  const Eigen::Vector3d dp = dir - da * c.axis;
  const double r = 0.5 * c.diameter_mm;
  const double a = dp.squaredNorm();
  const double cc = wp.squaredNorm() - r * r;
  if (a < 1e-24) {
    if (cc > 0) return 0.0;  // parallel to the axis, outside
  } else {
    // |wp + t dp|^2 = r^2: a t^2 + 2 b t + cc = 0.
    const double b = wp.dot(dp);
    const double disc = b * b - a * cc;
    if (disc <= 0) return 0.0;
    const double root = std::sqrt(disc);
    t0 = std::max(t0, (-b - root) / a);
    t1 = std::min(t1, (-b + root) / a);
  }
  return t1 > t0 ? (t1 - t0) * dir.norm() : 0.0;
}

int AddCylinder(const View& view, const MetalCylinder& cylinder, const CompositeOptions& options,
                ImageF& line_integrals, std::vector<int>* changed_pixels) {
  const core::Status valid = cylinder.Validate();
  STATION_CHECK(valid.ok(), "AddCylinder: " + valid.error().message);
  const core::Status valid_options = options.Validate();
  STATION_CHECK(valid_options.ok(), "AddCylinder: " + valid_options.error().message);
  STATION_CHECK(line_integrals.width == view.width && line_integrals.height == view.height,
                "AddCylinder: image size differs from the view's");
  const Footprint f = FootprintOf(view, cylinder);
  if (f.v1 < f.v0) return 0;
  const ViewRays rays(view);
  // Centre-ray chords over the spans, in a buffer with a ring of zeros
  // around the footprint's box, so the edge test needs no bounds checks.
  const int bw = f.u_max - f.u_min + 3;
  const int bh = f.v1 - f.v0 + 3;
  std::vector<float> chord(static_cast<std::size_t>(bw) * bh, 0.0f);
  const auto at = [&](int u, int v) {
    return &chord[static_cast<std::size_t>(v - f.v0 + 1) * bw + (u - f.u_min + 1)];
  };
  for (int v = f.v0; v <= f.v1; ++v) {
    const auto [u0, u1] = f.spans[static_cast<size_t>(v - f.v0)];
    for (int u = u0; u <= u1; ++u) {
      *at(u, v) = static_cast<float>(CylinderChordMm(cylinder, rays.source, rays.Dir(u, v)));
    }
  }
  const int n = options.samples_per_side;
  int changed = 0;
  for (int v = f.v0; v <= f.v1; ++v) {
    const auto [u0, u1] = f.spans[static_cast<size_t>(v - f.v0)];
    for (int u = u0; u <= u1; ++u) {
      const float* c = at(u, v);
      // An edge pixel: it or a 4-neighbour misses while another hits. Inside
      // the chord is smooth and the centre ray stands for the pixel.
      const bool hit = c[0] > 0;
      const bool edge =
          hit != (c[-1] > 0) || hit != (c[1] > 0) || hit != (c[-bw] > 0) || hit != (c[bw] > 0);
      double added = cylinder.mu_per_mm * c[0];
      if (n > 1 && edge) added = EdgeIntegral(rays, cylinder, n, u, v);
      if (added <= 0) continue;
      line_integrals.at(u, v) += static_cast<float>(added);
      if (changed_pixels != nullptr) changed_pixels->push_back(v * view.width + u);
      ++changed;
    }
  }
  return changed;
}

ViewIntegrals KeepIntegrals(View view, ImageF line_integrals, const DrrOptions& options) {
  ViewIntegrals kept{std::move(view), std::move(line_integrals), {}, {}};
  kept.window = FluoroscopyWindow(kept.line_integrals, options);
  if (options.noise_photons == 0) {
    // The window just found, fixed: the auto window's percentiles are the
    // dearest part of the mapping (a tenth of a 256^2 preview's CPU time).
    DrrOptions fixed = options;
    fixed.auto_window = false;
    fixed.window_low = kept.window.low;
    fixed.window_high = kept.window.high;
    kept.image = ToFluoroscopy(kept.line_integrals, fixed);
  }
  return kept;
}

Image8 CompositeFluoroscopy(const ViewIntegrals& integrals,
                            const std::vector<MetalCylinder>& cylinders,
                            const CompositeOptions& options, const DrrOptions& drr) {
  DrrOptions fixed = drr;
  fixed.auto_window = false;
  fixed.window_low = integrals.window.low;
  fixed.window_high = integrals.window.high;
  ImageF l = integrals.line_integrals;
  const bool sparse = drr.noise_photons == 0 && integrals.image.width == l.width &&
                      integrals.image.height == l.height;
  std::vector<int> changed;
  for (const auto& cylinder : cylinders) {
    AddCylinder(integrals.view, cylinder, options, l, sparse ? &changed : nullptr);
  }
  // Noise changes every pixel; without it only the tools' pixels differ
  // from the CT's own image (same window), so only they are mapped again.
  if (!sparse) return ToFluoroscopy(l, fixed);
  Image8 out = integrals.image;
  const Collimator collimator(l.width, l.height, fixed);
  for (const int i : changed) {
    const int u = i % l.width, v = i / l.width;
    if (collimator.Inside(u, v))
      out.pixels[i] = FluoroscopyPixel(l.pixels[i], integrals.window, fixed.gamma);
  }
  return out;
}

}  // namespace station::ct
