// Tip accuracy of the thesis' pipeline (Appendix B: 12-point DLT per camera,
// two-view linear reconstruction, Kabsch) beside the project's pipeline, on
// the synthetic rig, measured in the same run with the same observations.
//   thesis_pipeline_bench [--poses N] [--noise PX] [--seed S]
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <random>
#include <string>
#include <vector>

#include <Eigen/Dense>

#include "core/dlt.h"
#include "core/rigid_fit.h"
#include "core/triangulation.h"
#include "tests/support/synthetic_rig.h"

namespace {

using namespace station;

// Thesis eq. (4.6): with L1..L11 from the DLT (P normalised so P(2,3) = 1),
// solve the stacked 4x3 system for (x, y, z) by least squares.
Eigen::Vector3d ThesisReconstruct(const std::vector<core::Matrix34d>& Ps,
                                  const std::vector<Eigen::Vector2d>& uvs) {
  Eigen::MatrixXd A(2 * Ps.size(), 3);
  Eigen::VectorXd b(2 * Ps.size());
  for (size_t i = 0; i < Ps.size(); ++i) {
    const core::Matrix34d L = Ps[i] / Ps[i](2, 3);
    const double u = uvs[i].x(), v = uvs[i].y();
    const auto r = static_cast<Eigen::Index>(2 * i);
    A.row(r) << L(0, 0) - L(2, 0) * u, L(0, 1) - L(2, 1) * u, L(0, 2) - L(2, 2) * u;
    A.row(r + 1) << L(1, 0) - L(2, 0) * v, L(1, 1) - L(2, 1) * v, L(1, 2) - L(2, 2) * v;
    b(r) = u - L(0, 3);
    b(r + 1) = v - L(1, 3);
  }
  return A.colPivHouseholderQr().solve(b);
}

// Kabsch (1976) via SVD, as the thesis' Transformation.transformation_3d.
core::RigidTransform Kabsch(const std::vector<Eigen::Vector3d>& from, const std::vector<Eigen::Vector3d>& to) {
  Eigen::Vector3d cf = Eigen::Vector3d::Zero(), ct = Eigen::Vector3d::Zero();
  for (size_t i = 0; i < from.size(); ++i) {
    cf += from[i];
    ct += to[i];
  }
  cf /= static_cast<double>(from.size());
  ct /= static_cast<double>(to.size());
  Eigen::Matrix3d H = Eigen::Matrix3d::Zero();
  for (size_t i = 0; i < from.size(); ++i) H += (from[i] - cf) * (to[i] - ct).transpose();
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(H, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d R = svd.matrixV() * svd.matrixU().transpose();
  if (R.determinant() < 0) {
    Eigen::Matrix3d V = svd.matrixV();
    V.col(2) *= -1;
    R = V * svd.matrixU().transpose();
  }
  return {R, ct - R * cf};
}

struct Stats {
  std::vector<double> errors;
  void Add(double e) { errors.push_back(e); }
  double Rms() const {
    double s = 0;
    for (double e : errors) s += e * e;
    return errors.empty() ? NAN : std::sqrt(s / static_cast<double>(errors.size()));
  }
  double P95() const {
    if (errors.empty()) return NAN;
    std::vector<double> e = errors;
    std::sort(e.begin(), e.end());
    return e[static_cast<size_t>(0.95 * static_cast<double>(e.size() - 1))];
  }
};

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
    if (a == "--poses") poses = std::atoi(argv[++i]);
    else if (a == "--noise") noise_px = std::atof(argv[++i]);
    else if (a == "--seed") seed = static_cast<unsigned>(std::atoi(argv[++i]));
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
    for (const auto& cam : rig.cameras) seen.push_back(testing::ObserveMarkers(cam, probe, pose, noise_px, rng));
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
        (variant == 0 ? project_dlt : project_exact).Add((fit->tip_in_world - pose.translation).norm());
      }
    }
    floor.Add(testing::TipErrorFloorMm(rig.cameras, probe, pose, noise_px));
  }

  std::printf("Synthetic rig: 2 cameras 1920x1080, Pi Camera V2-like distortion, %.2f px centroid noise,\n"
              "thesis probe, %zu poses over the 50 cm workspace (seed %u)\n\n",
              noise_px, thesis.errors.size(), seed);
  std::printf("%-58s %10s %10s\n", "method", "tip RMS mm", "p95 mm");
  auto row = [](const char* name, const Stats& s) { std::printf("%-58s %10.3f %10.3f\n", name, s.Rms(), s.P95()); };
  row("thesis: 12-point DLT + 2-view linear + Kabsch", thesis);
  row("project pipeline, same DLT calibration", project_dlt);
  row("project pipeline, exact lens model (calibration target)", project_exact);
  row("Cramer-Rao floor (exact calibration)", floor);
  std::printf("\nratio thesis / project-with-lens-model: %.1fx\n", thesis.Rms() / project_exact.Rms());
  return 0;
}
