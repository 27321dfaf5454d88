// Digitally reconstructed radiographs: the interface and its options.
#pragma once

#include <cstdint>

#include "core/result.h"
#include "ct/carm_geometry.h"
#include "ct/image.h"
#include "ct/volume.h"

namespace station::ct {

struct DrrOptions {
  // Linear attenuation of water at the effective beam energy, 1/mm. 0.0205 is
  // water at ~60 keV (NIST XCOM: mu/rho = 0.2059 cm^2/g). HU -> mu by the HU
  // definition mu = mu_water (1 + HU / 1000), clamped at 0 below air.
  double mu_water_per_mm = 0.0205;
  // Voxels below this HU are treated as air (mu = 0): real air reads -1000
  // with noise, and exact zeros let the renderer skip empty space.
  double air_threshold_hu = -950.0;
  // Display window on the line integral L = -ln(I / I0). Auto: from the 0.5th
  // to the 99.5th percentile of L inside the collimated field.
  bool auto_window = true;
  double window_low = 0.0;
  double window_high = 10.0;
  double gamma = 1.0;  // applied to the windowed attenuation before inverting
  // Circular collimator: pixels outside a circle of this fraction of the
  // half-size of the shorter image side are black.
  bool collimator = true;
  double collimator_fraction = 0.98;
  // Quantum noise: incident photons per pixel (0 = none). Gaussian
  // approximation to Poisson counts N ~ N0 exp(-L), seeded.
  double noise_photons = 0.0;
  std::uint32_t noise_seed = 1;
  int threads = 0;  // 0: one per hardware thread
  // Ray pitch in pixels for Render. 1 casts one ray per pixel; k > 1 casts
  // rays on every k-th pixel (and the last row and column) and interpolates
  // the line integrals bilinearly between them. 0 (auto) picks the largest
  // pitch, up to 4, that keeps at least one ray per projected voxel width at
  // the isocentre (the CT holds no finer detail to sample).
  // LineIntegrals always casts one ray per pixel.
  int ray_pitch_px = 0;

  core::Status Validate() const;
};

// Renders C-arm views of CT volumes. Implementations are thread-safe: Render
// may be called concurrently for different views.
class DrrRenderer {
 public:
  virtual ~DrrRenderer() = default;
  // Line integral of mu (dimensionless, -ln of the transmission) along the
  // ray from the view's source through each pixel centre; rays are built from
  // view.P alone. Precondition: options.Validate() ok.
  virtual ImageF LineIntegrals(const Volume& volume, const View& view,
                               const DrrOptions& options) const = 0;
  // Line integrals cast every `pitch_px` pixels and interpolated bilinearly
  // in between (pitch 1: exactly LineIntegrals).
  virtual ImageF LineIntegralsAtPitch(const Volume& volume, const View& view,
                                      const DrrOptions& options, int pitch_px) const = 0;
  // The fluoroscopy image: line integrals (at options.ray_pitch_px) windowed
  // and inverted (bone dark, background bright), with optional noise and
  // collimator.
  Image8 Render(const Volume& volume, const View& view, const DrrOptions& options) const;
};

// The ray pitch Render uses for `options` (resolves 0 = auto, see DrrOptions).
int RayPitchPx(const Volume& volume, const View& view, const DrrOptions& options);

// The display mapping Render applies to line integrals.
Image8 ToFluoroscopy(const ImageF& line_integrals, const DrrOptions& options);

// The window on L that ToFluoroscopy uses (before noise): options' window,
// or with auto_window the percentiles of L inside the collimated field. A
// shot with metal reuses the CT's window (DrrOptions::auto_window false)
// so the metal does not stretch it and wash out the bone.
struct DisplayWindow {
  double low = 0.0;
  double high = 1.0;
};
DisplayWindow FluoroscopyWindow(const ImageF& line_integrals, const DrrOptions& options);

// One pixel of ToFluoroscopy inside the collimator (no noise): L windowed,
// gamma, inverted to 8 bits.
std::uint8_t FluoroscopyPixel(double line_integral, const DisplayWindow& window, double gamma);

// The circular collimator of DrrOptions on a w x h image.
struct Collimator {
  Collimator(int w, int h, const DrrOptions& options);
  bool Inside(int u, int v) const {
    if (!on) return true;
    const double du = u - cx;
    const double dv = v - cy;
    return du * du + dv * dv <= radius * radius;
  }
  bool on;
  double cx, cy, radius;
};

}  // namespace station::ct
