// Per-instant cost of tracking 1, 2 and 4 tools that share the four colour
// classes (MultiToolEstimator), on the synthetic rig, with the tip errors
// of the same run so that a faster but wrong assignment shows.
//   multi_tool_bench [--instants N] [--cameras C] [--noise PX] [--seed S]
#include <CLI/CLI.hpp>
#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include "core/rigid_fit.h"
#include "server/tracking/multi_tool_estimator.h"
#include "tests/support/synthetic_rig.h"

namespace {

using namespace station;

// Four tools on ids 1..4: the probe, the scope and the two scaled by 1.3 and
// 0.8 (every inter-marker distance changes by 20-30 %).
std::vector<core::ToolDefinition> FourTools() {
  std::vector<core::ToolDefinition> tools{core::ThesisProbe(), core::DemoScope(),
                                          core::ThesisProbe(), core::DemoScope()};
  const double scale[4] = {1.0, 1.0, 1.3, 0.8};
  tools[2].name = "probe_large";
  tools[3].name = "scope_small";
  for (size_t t = 2; t < 4; ++t)
    for (auto& [id, p] : tools[t].markers_in_tool) p *= scale[t];
  return tools;
}

// Tool t upright at its own spot of the workspace, swaying with time.
core::RigidTransform ToolPose(const testing::Rig& rig, size_t tool, double t_s) {
  const double t = static_cast<double>(tool);
  const double x = (tool % 2 ? 1 : -1) * 110.0, z = (tool / 2 ? 1 : -1) * 60.0 - 60.0;
  const Eigen::Vector3d tip = rig.workspace_centre + Eigen::Vector3d(x + 30 * std::sin(t_s + t), 0,
                                                                     z + 20 * std::sin(0.7 * t_s));
  const Eigen::Matrix3d r =
      (Eigen::AngleAxisd(0.3 * std::sin(0.5 * t_s + t), Eigen::Vector3d::UnitY()) *
       Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitX()))
          .toRotationMatrix();
  return core::RigidTransform{r, tip};
}

struct Options {
  int instants = 2000;
  int cameras = 2;
  double noise_px = 0.5;
  unsigned seed = 1;
};

void Run(const Options& o, size_t n_tools) {
  const auto rig = testing::MakeRig(testing::ServerRigOptions(o.cameras));
  std::vector<core::ToolDefinition> tools = FourTools();
  tools.resize(n_tools);
  server::tracking::PoseEstimatorOptions options;
  options.filter = false;
  server::tracking::MultiToolEstimator estimator(rig.cameras, tools, options);
  std::mt19937 rng(o.seed);
  std::vector<double> us;
  double sum2 = 0;
  int visible = 0, poses = 0;
  for (int i = 0; i < o.instants; ++i) {
    std::vector<core::RigidTransform> truth;
    for (size_t t = 0; t < n_tools; ++t) truth.push_back(ToolPose(rig, t, i / 60.0));
    server::tracking::FrameSet set;
    set.t_us = i * 16'667;
    for (size_t c = 0; c < rig.cameras.size(); ++c) {
      server::tracking::TimedFrame f;
      f.camera_index = c;
      f.frame = testing::ObserveTools(rig, c, tools, truth, i, set.t_us, o.noise_px, rng, 20.0);
      set.frames.push_back(std::move(f));
    }
    const auto start = std::chrono::steady_clock::now();
    const auto out = estimator.Estimate(set);
    us.push_back(std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - start)
                     .count());
    for (size_t t = 0; t < n_tools; ++t) {
      ++poses;
      if (!out[t].visible) continue;
      ++visible;
      sum2 += (out[t].tip - truth[t] * tools[t].tip_in_tool).squaredNorm();
    }
  }
  std::sort(us.begin(), us.end());
  std::printf("| %zu | %.0f | %.0f | %.0f | %.1f %% | %.2f |\n", n_tools, us[us.size() / 2],
              us[us.size() * 95 / 100], us.back(), 100.0 * visible / poses,
              visible ? std::sqrt(sum2 / visible) : 0.0);
}

}  // namespace

int main(int argc, char** argv) {
  Options o;
  CLI::App app{"Per-instant cost of tracking several tools sharing colour classes"};
  app.add_option("--instants", o.instants, "frame sets per tool count")->check(CLI::PositiveNumber);
  app.add_option("--cameras", o.cameras, "cameras of the synthetic rig")->check(CLI::Range(2, 8));
  app.add_option("--noise", o.noise_px, "centroid noise, px")->check(CLI::NonNegativeNumber);
  app.add_option("--seed", o.seed, "random seed");
  CLI11_PARSE(app, argc, argv);
  std::printf("%d instants, %d cameras, %.2f px noise, seed %u, markers within 20 px hidden\n\n",
              o.instants, o.cameras, o.noise_px, o.seed);
  std::printf("| tools | median us | p95 us | max us | posed | tip RMS mm |\n");
  std::printf("|---|---|---|---|---|---|\n");
  for (size_t n : {1, 2, 4}) Run(o, n);
  return 0;
}
