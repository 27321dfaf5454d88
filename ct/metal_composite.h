// Metal instruments in a C-arm view: the line integral through each tool's
// cylindrical shaft added to a view's CT line integrals (before the display
// transform), so a fluoroscopy shot shows the metal as a real C-arm would.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "core/result.h"
#include "ct/carm_geometry.h"
#include "ct/drr_renderer.h"
#include "ct/image.h"

namespace station::ct {

// Linear attenuation (1/mm) of an instrument material at the DRR's effective
// energy (~60 keV, as DrrOptions::mu_water_per_mm): "steel" (also
// "stainless", "stainless steel") and "titanium" (case-insensitive). Error
// for any other name.
core::Result<double> MaterialMuPerMm(const std::string& material);

// A solid metal cylinder: the shaft of a tool, in CT patient LPS mm. It
// starts at the tip (the centre of its flat end face) and runs along `axis`
// for `length_mm`.
struct MetalCylinder {
  Eigen::Vector3d tip_mm = Eigen::Vector3d::Zero();
  Eigen::Vector3d axis = Eigen::Vector3d::UnitZ();  // unit, tip towards the handle
  double length_mm = 0.0;
  double diameter_mm = 0.0;
  double mu_per_mm = 0.0;
  core::Status Validate() const;  // positive sizes and mu, unit axis
};

// Chord length (mm) of the ray source + t dir (t >= 0) through the cylinder;
// 0 when it misses. `dir` need not be unit.
double CylinderChordMm(const MetalCylinder& cylinder, const Eigen::Vector3d& source,
                       const Eigen::Vector3d& dir);

struct CompositeOptions {
  // Sub-rays per pixel side. 1: one ray through the pixel centre, as the
  // DRR casts (the edges still fade, with the chord). n > 1: n x n rays
  // whose transmissions are averaged, -ln(mean exp(-mu c)), as a detector
  // pixel integrates photons: edge pixels get the covered fraction.
  int samples_per_side = 2;
  core::Status Validate() const;
};

// Adds mu * chord for the cylinder to every pixel of `line_integrals` (the
// view's image, same size) whose ray crosses it; rays are built from view.P
// alone, as the DRR renderer builds them. Precondition (STATION_CHECK):
// cylinder and options valid, image size = view size. Returns the number of
// pixels changed; their indices (v * width + u) are appended to
// `changed_pixels` when given. Cost: the footprint's pixels (rows spanned
// by the projected hull), not the image's.
int AddCylinder(const View& view, const MetalCylinder& cylinder, const CompositeOptions& options,
                ImageF& line_integrals, std::vector<int>* changed_pixels = nullptr);

// A view's line integrals kept for compositing, with the window of the CT
// alone and (optional) its image ToFluoroscopy(line_integrals) in that
// window, which lets a noise-free shot re-map only the tools' pixels.
struct ViewIntegrals {
  View view;
  ImageF line_integrals;
  DisplayWindow window;
  Image8 image;  // empty: the shot maps every pixel
};

// Keeps a view's integrals: the window of the CT and its image.
ViewIntegrals KeepIntegrals(View view, ImageF line_integrals, const DrrOptions& options);

// The fluoroscopy image of the view with the tools in it: a copy of the CT
// line integrals plus each cylinder, through ToFluoroscopy with the CT's
// window (noise and collimator from `drr`).
Image8 CompositeFluoroscopy(const ViewIntegrals& integrals,
                            const std::vector<MetalCylinder>& cylinders,
                            const CompositeOptions& options, const DrrOptions& drr);

}  // namespace station::ct
