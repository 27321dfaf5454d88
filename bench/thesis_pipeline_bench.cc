// Tip accuracy of the thesis' pipeline (Appendix B: 12-point DLT per camera,
// two-view linear reconstruction, Kabsch) beside the project's pipeline, on
// the synthetic rig, measured in the same run with the same observations.
//   thesis_pipeline_bench [--poses N] [--noise PX] [--seed S]
#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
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

}  // namespace

int main(int argc, char** argv) {
  int poses = 2000;
  double noise_px = 0.5;
  unsigned seed = 1;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--help" || a == "-h") {
      std::printf("usage: thesis_pipeline_bench [--poses N] [--noise PX] [--seed S]\n");
      return 0;
    }
    if (i + 1 >= argc) {
      std::fprintf(stderr, "thesis_pipeline_bench: %s needs a value\n", a.c_str());
      return 2;
    }
    if (a == "--poses")
      poses = std::atoi(argv[++i]);
    else if (a == "--noise")
      noise_px = std::atof(argv[++i]);
    else if (a == "--seed")
      seed = static_cast<unsigned>(std::atoi(argv[++i]));
    else {
      std::fprintf(stderr, "thesis_pipeline_bench: unknown option %s\n", a.c_str());
      return 2;
    }
  }

  const auto rig = testing::MakeRig({.num_cameras = 2});
  const core::ToolDefinition probe = core::ThesisProbe();
  const core::PointSet frame = testing::ThesisFrame();
  std::mt19937 rng(seed);

  // Thesis calibration: DLT from the 12 frame markers as each camera sees
  // them (raw, distorted pixels with centroid noise).
  std::vector<core::Matrix34d> thesis_P;
  for (const auto& cam : rig.cameras) {
    std::vector<Eigen::Vector3d> X;
    std::vector<Eigen::Vector2d> x;
    for (const auto& [id, px] : testing::ObservePoints(cam, frame.points, noise_px, rng)) {
      X.push_back(frame.points.at(id));
      x.push_back(px);
    }
    auto dlt = core::CalibrateDlt(X, x);
    if (!dlt.ok()) {
      std::fprintf(stderr, "DLT failed: %s\n", dlt.error().message.c_str());
      return 1;
    }
    thesis_P.push_back(dlt->P);
  }

  Stats thesis, project_dlt, project_exact, floor;
  for (int n = 0; n < poses; ++n) {
    const core::RigidTransform pose = testing::RandomToolPose(rig, rng);
    std::vector<std::map<int, Eigen::Vector2d>> seen;
    for (const auto& cam : rig.cameras)
      seen.push_back(testing::ObserveMarkers(cam, probe, pose, noise_px, rng));
    bool all = true;
    for (const auto& s : seen) all = all && s.size() == probe.markers_in_tool.size();
    if (!all) continue;  // the thesis pipeline needs all four markers in both views

    // (a) Thesis: linear reconstruction with the DLT matrices, Kabsch, tip.
    std::vector<Eigen::Vector3d> model, measured;
    for (const auto& [id, m] : probe.markers_in_tool) {
      model.push_back(m);
      measured.push_back(ThesisReconstruct(thesis_P, {seen[0].at(id), seen[1].at(id)}));
    }
    thesis.Add((Kabsch(model, measured) * probe.tip_in_tool - pose.translation).norm());

    // (b) Project pipeline on the same DLT calibration (Gauss-Newton
    // triangulation, Umeyama with outlier rejection).
    // (c) Project pipeline with the exact lens model (what calibration
    // with intrinsics aims for); (d) the Cramér-Rao floor.
    for (int variant = 0; variant < 2; ++variant) {
      std::map<int, Eigen::Vector3d> markers;
      for (const auto& [id, m] : probe.markers_in_tool) {
        std::vector<core::ViewObservation> views;
        for (size_t c = 0; c < rig.cameras.size(); ++c) {
          if (variant == 0) {
            views.push_back({thesis_P[c], seen[c].at(id)});
          } else if (auto ideal = rig.cameras[c].Undistort(seen[c].at(id)); ideal.ok()) {
            views.push_back({rig.cameras[c].ideal_projection(), *ideal});
          }
        }
        if (auto t = core::Triangulate(views)) markers[id] = t->point_in_world;
      }
      core::ToolFitOptions loose;
      loose.max_rms_mm = 1e9;  // measure, do not gate
      if (auto fit = core::FitTool(probe, markers, loose)) {
        (variant == 0 ? project_dlt : project_exact)
            .Add((fit->tip_in_world - pose.translation).norm());
      }
    }
    floor.Add(testing::TipErrorFloorMm(rig.cameras, probe, pose, noise_px));
  }

  std::printf(
      "Synthetic rig: 2 cameras 1920x1080, Pi Camera V2-like distortion, %.2f px centroid noise,\n"
      "thesis probe, %zu poses over the 50 cm workspace (seed %u)\n\n",
      noise_px, thesis.errors.size(), seed);
  std::printf("%-58s %10s %10s\n", "method", "tip RMS mm", "p95 mm");
  auto row = [](const char* name, const Stats& s) {
    std::printf("%-58s %10.3f %10.3f\n", name, s.Rms(), s.P95());
  };
  row("thesis: 12-point DLT + 2-view linear + Kabsch", thesis);
  row("project pipeline, same DLT calibration", project_dlt);
  row("project pipeline, exact lens model (calibration target)", project_exact);
  row("Cramer-Rao floor (exact calibration)", floor);
  std::printf("\nratio thesis / project-with-lens-model: %.1fx\n",
              thesis.Rms() / project_exact.Rms());
  return 0;
}
