// Tip accuracy of the thesis' pipeline (Appendix B: 12-point DLT per camera,
// two-view linear reconstruction, Kabsch) beside the project's pipeline, on
// the synthetic rig, measured in the same run with the same observations.
//   thesis_pipeline_bench [--poses N] [--noise PX] [--seed S]
#include <CLI/CLI.hpp>
#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "bench/thesis_method.h"
#include "core/dlt.h"
#include "core/rigid_fit.h"
#include "core/triangulation.h"
#include "tests/support/synthetic_rig.h"

namespace {

using namespace station;

using bench::Kabsch;
using bench::Stats;
using bench::ThesisReconstruct;

struct Options {
  int poses = 2000;
  double noise_px = 0.5;
  unsigned seed = 1;
};

// The tip errors of each method over the same poses.
struct Errors {
  Stats thesis, project_dlt, project_exact, floor;
};

// Thesis calibration: DLT from the 12 frame markers as each camera sees them
// (raw, distorted pixels with centroid noise).
core::Result<std::vector<core::Matrix34d>> ThesisCalibration(const testing::Rig& rig,
                                                             double noise_px, std::mt19937& rng) {
  const core::PointSet frame = testing::ThesisFrame();
  std::vector<core::Matrix34d> thesis_P;
  for (const auto& cam : rig.cameras) {
    std::vector<Eigen::Vector3d> X;
    std::vector<Eigen::Vector2d> x;
    for (const auto& [id, px] : testing::ObservePoints(cam, frame.points, noise_px, rng)) {
      X.push_back(frame.points.at(id));
      x.push_back(px);
    }
    auto dlt = core::CalibrateDlt(X, x);
    if (!dlt.ok()) return core::Fail("DLT failed: " + dlt.error().message);
    thesis_P.push_back(dlt->P);
  }
  return thesis_P;
}

using Views = std::vector<std::map<int, Eigen::Vector2d>>;

// (a) Thesis: linear reconstruction with the DLT matrices, Kabsch, tip.
double ThesisTipErrorMm(const std::vector<core::Matrix34d>& thesis_P,
                        const core::ToolDefinition& probe, const core::RigidTransform& pose,
                        const Views& seen) {
  std::vector<Eigen::Vector3d> model, measured;
  for (const auto& [id, m] : probe.markers_in_tool) {
    model.push_back(m);
    measured.push_back(ThesisReconstruct(thesis_P, {seen[0].at(id), seen[1].at(id)}));
  }
  return (Kabsch(model, measured) * probe.tip_in_tool - pose.translation).norm();
}

// (b) The project pipeline (Gauss-Newton triangulation, Umeyama with outlier
// rejection) on the thesis' DLT calibration, or (c) with the exact lens
// model (what calibration with intrinsics aims for). nullopt: no fit.
std::optional<double> ProjectTipErrorMm(const testing::Rig& rig,
                                        const std::vector<core::Matrix34d>& thesis_P,
                                        bool exact_lens, const core::ToolDefinition& probe,
                                        const core::RigidTransform& pose, const Views& seen) {
  std::map<int, Eigen::Vector3d> markers;
  for (const auto& [id, m] : probe.markers_in_tool) {
    std::vector<core::ViewObservation> views;
    for (size_t c = 0; c < rig.cameras.size(); ++c) {
      if (!exact_lens) {
        views.push_back({thesis_P[c], seen[c].at(id)});
      } else if (auto ideal = rig.cameras[c].Undistort(seen[c].at(id)); ideal.ok()) {
        views.push_back({rig.cameras[c].ideal_projection(), *ideal});
      }
    }
    if (auto t = core::Triangulate(views)) markers[id] = t->point_in_world;
  }
  core::ToolFitOptions loose;
  loose.max_rms_mm = 1e9;  // measure, do not gate
  auto fit = core::FitTool(probe, markers, loose);
  if (!fit) return std::nullopt;
  return (fit->tip_in_world - pose.translation).norm();
}

// Every method on the same random poses and observations; (d) the
// Cramér-Rao floor beside them.
Errors MeasureTipErrors(const testing::Rig& rig, const std::vector<core::Matrix34d>& thesis_P,
                        const Options& options, std::mt19937& rng) {
  const core::ToolDefinition probe = core::ThesisProbe();
  Errors errors;
  for (int n = 0; n < options.poses; ++n) {
    const core::RigidTransform pose = testing::RandomToolPose(rig, rng);
    Views seen;
    for (const auto& cam : rig.cameras)
      seen.push_back(testing::ObserveMarkers(cam, probe, pose, options.noise_px, rng));
    bool all = true;
    for (const auto& s : seen) all = all && s.size() == probe.markers_in_tool.size();
    if (!all) continue;  // the thesis pipeline needs all four markers in both views
    errors.thesis.Add(ThesisTipErrorMm(thesis_P, probe, pose, seen));
    if (auto e = ProjectTipErrorMm(rig, thesis_P, false, probe, pose, seen))
      errors.project_dlt.Add(*e);
    if (auto e = ProjectTipErrorMm(rig, thesis_P, true, probe, pose, seen))
      errors.project_exact.Add(*e);
    errors.floor.Add(testing::TipErrorFloorMm(rig.cameras, probe, pose, options.noise_px));
  }
  return errors;
}

void PrintTable(const Errors& e, const Options& options) {
  std::printf(
      "Synthetic rig: 2 cameras 1920x1080, Pi Camera V2-like distortion, %.2f px centroid noise,\n"
      "thesis probe, %zu poses over the 50 cm workspace (seed %u)\n\n",
      options.noise_px, e.thesis.errors.size(), options.seed);
  std::printf("%-58s %10s %10s\n", "method", "tip RMS mm", "p95 mm");
  auto row = [](const char* name, const Stats& s) {
    std::printf("%-58s %10.3f %10.3f\n", name, s.Rms(), s.P95());
  };
  row("thesis: 12-point DLT + 2-view linear + Kabsch", e.thesis);
  row("project pipeline, same DLT calibration", e.project_dlt);
  row("project pipeline, exact lens model (calibration target)", e.project_exact);
  row("Cramer-Rao floor (exact calibration)", e.floor);
  std::printf("\nratio thesis / project-with-lens-model: %.1fx\n",
              e.thesis.Rms() / e.project_exact.Rms());
}

}  // namespace

int main(int argc, char** argv) {
  Options options;
  CLI::App app{"Tip accuracy of the thesis' pipeline beside the project's, on the synthetic rig"};
  app.add_option("--poses", options.poses, "random probe poses")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--noise", options.noise_px, "centroid noise (px, standard deviation)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  app.add_option("--seed", options.seed, "random seed")->capture_default_str();
  CLI11_PARSE(app, argc, argv);

  const auto rig = testing::MakeRig({.num_cameras = 2});
  std::mt19937 rng(options.seed);
  const auto thesis_P = ThesisCalibration(rig, options.noise_px, rng);
  if (!thesis_P.ok()) {
    std::fprintf(stderr, "thesis_pipeline_bench: %s\n", thesis_P.error().message.c_str());
    return 1;
  }
  PrintTable(MeasureTipErrors(rig, *thesis_P, options, rng), options);
  return 0;
}
