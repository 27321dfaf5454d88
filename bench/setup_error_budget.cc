// Where the set-up workflow's tip error comes from: takes what
// tests/e2e/setup-workflow.test.mjs leaves behind (STATION_E2E_KEEP_DATA=1:
// the captures, the solved calibration and tool, the sim agents' rendered
// truth) and splits the tip error of a probe recording into its stages by
// swapping each solved part for the truth: centroids against the true
// centre projections, the tip with the true cameras and/or the true tip
// offset, and the solved cameras with their world moved onto the truth.
// Beside them: the poses' Cramer-Rao floor, the rigid fit the ML pose
// refines, the workflow's frame-independent reading (its tip path rigidly
// aligned to the truth's) and, with --frame, the world frame's share at
// best (Monte Carlo over frames measured to +- --frame-error-mm).
#include <CLI/CLI.hpp>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <random>
#include <string>
#include <vector>

#include "calib/pivot_calibration.h"
#include "core/files.h"
#include "core/io/file_io.h"
#include "core/rigid_fit.h"
#include "tests/support/synthetic_rig.h"

namespace {

using namespace station;

struct Truth {
  core::RigidTransform world_from_tool;
  std::vector<std::pair<int, Eigen::Vector2d>> centres;  // id, true centre projection (px)
};

// gt JSONL of one camera: seq -> truth.
std::map<int64_t, Truth> LoadTruth(const std::string& path) {
  std::map<int64_t, Truth> out;
  std::ifstream in(path);
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    const auto j = nlohmann::json::parse(line);
    Truth t;
    const auto& q = j["world_from_tool"]["rotation"];
    t.world_from_tool.rotation = Eigen::Quaterniond(q[0].get<double>(), q[1].get<double>(),
                                                    q[2].get<double>(), q[3].get<double>())
                                     .toRotationMatrix();
    const auto& p = j["world_from_tool"]["t"];
    t.world_from_tool.translation = {p[0].get<double>(), p[1].get<double>(), p[2].get<double>()};
    for (const auto& m : j["markers"]) {
      t.centres.emplace_back(m["id"].get<int>(),
                             Eigen::Vector2d(m["centre_projection"][0].get<double>(),
                                             m["centre_projection"][1].get<double>()));
    }
    out[j["seq"].get<int64_t>()] = t;
  }
  return out;
}

// Centroid minus true centre projection, per camera: mean vector and RMS.
void CentroidErrors(const std::vector<core::FrameMessage>& frames,
                    const std::map<std::string, std::map<int64_t, Truth>>& truth) {
  std::map<std::string, std::vector<Eigen::Vector2d>> d;
  for (const auto& f : frames) {
    auto cam = truth.find(f.camera);
    if (cam == truth.end()) continue;
    auto t = cam->second.find(f.seq);
    if (t == cam->second.end()) continue;
    for (const auto& m : f.markers) {
      double best = 3.0;
      Eigen::Vector2d e = Eigen::Vector2d::Zero();
      for (const auto& [id, c] : t->second.centres) {
        const Eigen::Vector2d diff = Eigen::Vector2d(m.u, m.v) - c;
        if (id == m.id && diff.norm() < best) {
          best = diff.norm();
          e = diff;
        }
      }
      if (best < 3.0) d[f.camera].push_back(e);
    }
  }
  for (const auto& [cam, v] : d) {
    Eigen::Vector2d mean = Eigen::Vector2d::Zero();
    double ss = 0;
    for (const auto& e : v) {
      mean += e;
      ss += e.squaredNorm();
    }
    mean /= static_cast<double>(v.size());
    std::printf(
        "  centroid - true centre projection, %s: %zu markers, mean (%.3f, %.3f) px, "
        "RMS %.3f px\n",
        cam.c_str(), v.size(), mean.x(), mean.y(), std::sqrt(ss / static_cast<double>(v.size())));
  }
}

struct TipStats {
  int n = 0;
  double ss = 0;
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  void Add(const Eigen::Vector3d& e) {
    ++n;
    ss += e.squaredNorm();
    sum += e;
  }
  void Print(const char* what) const {
    const Eigen::Vector3d mean = sum / std::max(1, n);
    std::printf("  %-58s %5d poses  RMS %.3f mm  mean (%.3f, %.3f, %.3f)\n", what, n,
                std::sqrt(ss / std::max(1, n)), mean.x(), mean.y(), mean.z());
  }
};

// Poses of `tool` in `frames` with `calibration`, by the truth of the
// reference camera's frame at each pose's instant.
std::map<int64_t, core::RigidTransform> Poses(
    const std::vector<core::FrameMessage>& frames, const core::Calibration& calibration,
    const core::ToolDefinition& tool, const std::map<std::string, std::map<int64_t, Truth>>& truth,
    std::map<int64_t, const Truth*>* truth_at,
    std::map<int64_t, calib::PivotPose>* pivot_poses = nullptr, bool ml_poses = true) {
  std::map<int64_t, const Truth*> at;
  for (const auto& f : frames) {
    auto cam = truth.find(f.camera);
    if (cam == truth.end()) continue;
    if (auto t = cam->second.find(f.seq); t != cam->second.end()) at[f.t_us] = &t->second;
  }
  std::map<int64_t, core::RigidTransform> out;
  // The sim agents are genlocked (one capture time per frame slot): pair
  // within 10 ms, not the default half median period, which with frames
  // dropped (4 agents on 2 cores) grows to a frame slot and pairs a moving
  // probe's neighbouring instants.
  calib::PivotOptions pairing;
  pairing.pair_tolerance_us = 10'000;
  pairing.refine_on_reprojection = ml_poses;
  auto poses = calib::ToolPosesFromRecording(frames, calibration, tool, pairing);
  if (!poses.ok()) {
    std::fprintf(stderr, "poses: %s\n", poses.error().message.c_str());
    return out;
  }
  for (const auto& p : *poses) {
    if (auto it = at.find(p.t_us); it != at.end()) {
      out[p.t_us] = p.world_from_tool;
      (*truth_at)[p.t_us] = it->second;
      if (pivot_poses) (*pivot_poses)[p.t_us] = p;
    }
  }
  return out;
}

// The rigid transform taking the solved reconstruction of the markers onto
// the true ones (the solved cameras without their world frame's error).
core::RigidTransform WorldCorrection(const std::map<int64_t, core::RigidTransform>& solved,
                                     const std::map<int64_t, const Truth*>& truth,
                                     const core::ToolDefinition& tool) {
  std::vector<Eigen::Vector3d> from, to;
  for (const auto& [seq, pose] : solved) {
    auto t = truth.find(seq);
    if (t == truth.end()) continue;
    for (const auto& [id, p] : tool.markers_in_tool) {
      from.push_back(pose * p);
      to.push_back(t->second->world_from_tool * p);
    }
  }
  auto fit = core::FitRigidTransform(from, to);
  if (!from.empty()) {
    // The similarity's scale too: a wand solve's scale error moves a pivot-
    // solved tip along the shaft by (scale - 1) x the tip-to-markers distance.
    Eigen::Matrix3Xd a(3, static_cast<Eigen::Index>(from.size())), b(3, a.cols());
    for (Eigen::Index i = 0; i < a.cols(); ++i) {
      a.col(i) = from[static_cast<size_t>(i)];
      b.col(i) = to[static_cast<size_t>(i)];
    }
    const Eigen::Matrix4d sim = Eigen::umeyama(a, b, true);
    std::printf("  similarity scale true/solved: %.5f\n", sim.block<3, 1>(0, 0).norm());
  }
  return fit.ok() ? *fit : core::RigidTransform::Identity();
}

template <typename T>
T OrDie(core::Result<T> r, const std::string& what) {
  if (!r.ok()) {
    std::fprintf(stderr, "%s: %s\n", what.c_str(), r.error().message.c_str());
    std::exit(1);
  }
  return std::move(*r);
}

// The truth's marker centres projected by `calibration` against the
// centre projections the agents rendered with (0 when they used the same cameras).
void ProjectionCheck(const core::Calibration& calibration, const core::ToolDefinition& tool,
                     const std::map<std::string, std::map<int64_t, Truth>>& truth) {
  for (const auto& [name, lines] : truth) {
    const core::Camera* cam = calibration.Find(name);
    if (cam == nullptr) continue;
    double worst = 0;
    for (const auto& [seq, t] : lines) {
      for (const auto& [id, c] : t.centres) {
        auto it = tool.markers_in_tool.find(id);
        if (it == tool.markers_in_tool.end()) continue;
        if (auto p = cam->Project(t.world_from_tool * it->second))
          worst = std::max(worst, (*p - c).norm());
      }
    }
    std::printf("  truth re-projected through the truth calibration, %s: worst %.4f px\n",
                name.c_str(), worst);
  }
}

// Pivot solves of the recording's poses (with the true cameras) with each
// pose's rotation or translation replaced by the truth: which of the two
// noisy parts biases the tip.
void PivotSplit(const std::vector<core::FrameMessage>& frames,
                const core::Calibration& truth_calibration, const core::ToolDefinition& tool,
                const std::map<std::string, std::map<int64_t, Truth>>& truth) {
  std::map<int64_t, const Truth*> at;
  std::map<int64_t, calib::PivotPose> fitted;
  const auto poses = Poses(frames, truth_calibration, tool, truth, &at, &fitted);
  // keep: 0 the measured poses, 1 and 2 with the true rotation or
  // translation (all without the errors-in-variables correction), 3 the
  // measured poses with it (SolvePivot's default on a recording).
  const auto solve = [&](const char* what, int keep) {
    std::vector<calib::PivotPose> in;
    for (const auto& [t_us, pose] : poses) {
      calib::PivotPose p;
      if (keep == 3) p = fitted.at(t_us);
      p.t_us = t_us;
      p.world_from_tool = pose;
      if (keep == 1) p.world_from_tool.rotation = at.at(t_us)->world_from_tool.rotation;
      if (keep == 2) p.world_from_tool.translation = at.at(t_us)->world_from_tool.translation;
      in.push_back(p);
    }
    auto r = calib::SolvePivot(in, calib::PivotOptions{});
    if (!r.ok()) return;
    const Eigen::Vector3d e = r->tip_in_tool - tool.tip_in_tool;
    std::printf("  pivot, true cameras, %-28s tip error (%.3f, %.3f, %.3f) mm\n", what, e.x(),
                e.y(), e.z());
  };
  solve("measured poses:", 0);
  solve("true rotations:", 1);
  solve("true translations:", 2);
  solve("measured, bias-corrected:", 3);
  // The same instants with the true markers plus isotropic noise, fitted:
  // what the pivot estimator itself does at this pose noise.
  std::mt19937 rng(3);
  for (double sigma_mm : {0.1, 0.3, 0.5}) {
    Eigen::Vector3d mean_error = Eigen::Vector3d::Zero(), origin_error = Eigen::Vector3d::Zero(),
                    corrected_error = Eigen::Vector3d::Zero();
    int origins = 0;
    const int trials = 20;
    for (int trial = 0; trial < trials; ++trial) {
      std::normal_distribution<double> normal(0.0, sigma_mm);
      std::vector<calib::PivotPose> in, in_corrected;
      for (const auto& [t_us, t] : at) {
        std::map<int, Eigen::Vector3d> markers;
        for (const auto& [id, p] : tool.markers_in_tool) {
          markers[id] =
              t->world_from_tool * p + Eigen::Vector3d(normal(rng), normal(rng), normal(rng));
        }
        if (auto fit = core::FitTool(tool, markers)) {
          calib::PivotPose pose;
          pose.t_us = t_us;
          pose.world_from_tool = fit->world_from_tool;
          in.push_back(pose);
          calib::SetPoseUncertainty(tool, fit->markers_used, fit->rms_mm, pose);
          in_corrected.push_back(pose);
          origin_error += t->world_from_tool.rotation.transpose() *
                          (fit->world_from_tool.translation - t->world_from_tool.translation);
          ++origins;
        }
      }
      if (auto r = calib::SolvePivot(in, calib::PivotOptions{}); r.ok())
        mean_error += (r->tip_in_tool - tool.tip_in_tool) / trials;
      if (auto r = calib::SolvePivot(in_corrected, calib::PivotOptions{}); r.ok())
        corrected_error += (r->tip_in_tool - tool.tip_in_tool) / trials;
    }
    std::printf(
        "  pivot, true markers + %.1f mm isotropic noise: mean tip error over %d trials "
        "(%.3f, %.3f, %.3f) mm\n",
        sigma_mm, trials, mean_error.x(), mean_error.y(), mean_error.z());
    std::printf("    ... bias-corrected (SetPoseUncertainty): (%.3f, %.3f, %.3f) mm\n",
                corrected_error.x(), corrected_error.y(), corrected_error.z());
    origin_error /= std::max(1, origins);
    std::printf("    mean error of the fitted tool origin (tool frame): (%.4f, %.4f, %.4f) mm\n",
                origin_error.x(), origin_error.y(), origin_error.z());
  }
}

// The tips of `measured` moved by the rigid transform (no scale) that best
// maps them onto `truth`: the frame-independent reading of a tip path.
std::vector<Eigen::Vector3d> RigidlyAligned(const std::vector<Eigen::Vector3d>& measured,
                                            const std::vector<Eigen::Vector3d>& truth) {
  auto fit = core::FitRigidTransform(measured, truth);
  if (!fit.ok()) return measured;
  std::vector<Eigen::Vector3d> out;
  for (const auto& p : measured) out.push_back(*fit * p);
  return out;
}

double RmsDistance(const std::vector<Eigen::Vector3d>& a, const std::vector<Eigen::Vector3d>& b) {
  double ss = 0;
  for (size_t i = 0; i < a.size(); ++i) ss += (a[i] - b[i]).squaredNorm();
  return std::sqrt(ss / static_cast<double>(std::max<size_t>(1, a.size())));
}

// The e2e's "calliper" error on the frame (tests/e2e/setup-workflow.mjs
// measuredFrame: the same LCG, each coordinate + U(-0.5, 0.5) mm in the
// points' id order), scaled to +-half_range_mm.
core::PointSet E2eMeasuredFrame(const core::PointSet& truth, double half_range_mm) {
  int64_t seed = 7;
  const auto rand = [&] {
    seed = (seed * 1103515245 + 12345) % 2147483648;
    return static_cast<double>(seed) / 2147483648.0 - 0.5;
  };
  core::PointSet out = truth;
  for (auto& [id, p] : out.points)
    for (int i = 0; i < 3; ++i) p[i] += 2 * half_range_mm * rand();
  return out;
}

// The world frame's share of the tip error at best: the frame's points
// reconstructed exactly and aligned (rigid, least squares) onto their
// coordinates as measured, each coordinate off by U(-e, e); the tip RMS
// over the recording's true tips of the world this alignment defines,
// over Monte Carlo draws, and for the e2e's own draw. Nothing else in it:
// the error every calibration from this frame carries.
void FrameShare(const core::PointSet& frame, double half_range_mm,
                const std::vector<Eigen::Vector3d>& tips) {
  std::vector<Eigen::Vector3d> true_points;
  for (const auto& [id, p] : frame.points) true_points.push_back(p);
  const auto tip_rms = [&](const core::PointSet& measured) {
    std::vector<Eigen::Vector3d> given;
    for (const auto& [id, p] : measured.points) given.push_back(p);
    auto world_from_true = core::FitRigidTransform(true_points, given);
    double ss = 0;
    for (const auto& t : tips) ss += ((*world_from_true) * t - t).squaredNorm();
    return std::sqrt(ss / static_cast<double>(std::max<size_t>(1, tips.size())));
  };
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-half_range_mm, half_range_mm);
  std::vector<double> rms;
  double ss = 0;
  const int draws = 2000;
  for (int d = 0; d < draws; ++d) {
    core::PointSet measured = frame;
    for (auto& [id, p] : measured.points) p += Eigen::Vector3d(u(rng), u(rng), u(rng));
    rms.push_back(tip_rms(measured));
    ss += rms.back() * rms.back();
  }
  std::sort(rms.begin(), rms.end());
  std::printf(
      "  world frame known to +-%.2f mm (%zu points), exact reconstruction: tip RMS over the "
      "recording's true tips %.3f mm RMS over %d draws (median %.3f, p95 %.3f); the e2e's "
      "draw %.3f mm\n",
      half_range_mm, frame.points.size(), std::sqrt(ss / draws), draws, rms[draws / 2],
      rms[draws * 95 / 100], tip_rms(E2eMeasuredFrame(frame, half_range_mm)));
}

// The Cramer-Rao floor of each matched pose (every marker in every
// camera), at `noise_px` per axis (the e2e's centroid noise).
void PrintCramerRaoFloor(const std::map<int64_t, const Truth*>& truth_at,
                         const core::Calibration& truth_calibration,
                         const core::ToolDefinition& truth_tool, double noise_px) {
  double ss_floor = 0;
  for (const auto& [t_us, t] : truth_at) {
    const double f = testing::TipErrorFloorMm(truth_calibration.cameras, truth_tool,
                                              t->world_from_tool, noise_px);
    ss_floor += f * f;
  }
  std::printf("  %-58s %5zu poses  RMS %.3f mm (at %.2f px per axis)\n",
              "Cramer-Rao floor of the true poses", truth_at.size(),
              std::sqrt(ss_floor / static_cast<double>(std::max<size_t>(1, truth_at.size()))),
              noise_px);
}

// The solved world's and tip's offsets from the truth.
void PrintSolvedParts(const core::RigidTransform& correction,
                      const core::ToolDefinition& solved_tool,
                      const core::ToolDefinition& truth_tool) {
  std::printf("  world correction (solved -> true): %.3f deg, (%.3f, %.3f, %.3f) mm\n",
              core::RotationAngleDeg(correction.rotation, Eigen::Matrix3d::Identity()),
              correction.translation.x(), correction.translation.y(), correction.translation.z());
  std::printf("  solved tip - true tip (tool frame): (%.3f, %.3f, %.3f) mm\n",
              solved_tool.tip_in_tool.x() - truth_tool.tip_in_tool.x(),
              solved_tool.tip_in_tool.y() - truth_tool.tip_in_tool.y(),
              solved_tool.tip_in_tool.z() - truth_tool.tip_in_tool.z());
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"error budget of the set-up workflow's tip, from the e2e's kept files"};
  std::string truth_cal, solved_cal, truth_tool_path, solved_tool_path, recording;
  std::vector<std::string> gt_paths, centroid_recordings;
  app.add_option("--truth-calibration", truth_cal, "the rendered rig")->required();
  app.add_option("--calibration", solved_cal, "the solved calibration (wand + frame)")->required();
  app.add_option("--truth-tool", truth_tool_path, "the rendered tool")->required();
  app.add_option("--tool", solved_tool_path, "the pivot-solved tool")->required();
  app.add_option("--recording", recording, "a probe recording (.jsonl)")->required();
  app.add_option("--gt", gt_paths, "the recording's truth, CAMERA=gt.jsonl (repeat)")->required();
  std::string frame_path;
  double frame_error_mm = 0.5;
  app.add_option("--frame", frame_path, "the true frame (data/demo/frame.json): its share");
  app.add_option("--frame-error-mm", frame_error_mm, "each frame coordinate's error, +- mm")
      ->capture_default_str();
  double noise_px = 0.5;
  app.add_option("--noise-px", noise_px, "centroid noise per axis for the Cramer-Rao floor")
      ->capture_default_str();
  CLI11_PARSE(app, argc, argv);

  const auto truth_calibration = OrDie(core::LoadCalibration(truth_cal), truth_cal);
  const auto solved_calibration = OrDie(core::LoadCalibration(solved_cal), solved_cal);
  const auto truth_tool = OrDie(core::LoadTool(truth_tool_path), truth_tool_path);
  const auto solved_tool = OrDie(core::LoadTool(solved_tool_path), solved_tool_path);
  const auto frames = OrDie(core::LoadFrameRecording(recording), recording);
  std::map<std::string, std::map<int64_t, Truth>> truth;
  for (const auto& g : gt_paths) {
    const auto eq = g.find('=');
    truth[g.substr(0, eq)] = LoadTruth(g.substr(eq + 1));
  }
  std::printf("%s: %zu frames\n", recording.c_str(), frames.size());
  CentroidErrors(frames, truth);
  ProjectionCheck(truth_calibration, truth_tool, truth);
  PivotSplit(frames, truth_calibration, truth_tool, truth);

  std::map<int64_t, const Truth*> truth_at;
  const auto true_poses = Poses(frames, truth_calibration, truth_tool, truth, &truth_at);
  const auto solved_poses = Poses(frames, solved_calibration, truth_tool, truth, &truth_at);
  const core::RigidTransform correction = WorldCorrection(solved_poses, truth_at, truth_tool);
  PrintSolvedParts(correction, solved_tool, truth_tool);
  std::map<int64_t, const Truth*> fit_truth_at;
  const auto fit_poses =
      Poses(frames, truth_calibration, truth_tool, truth, &fit_truth_at, nullptr, false);
  TipStats exact, exact_fit, exact_solved_tip, cams, cams_aligned, all;
  std::vector<Eigen::Vector3d> workflow_tips, workflow_truth;
  for (const auto& [t_us, t] : truth_at) {
    const Eigen::Vector3d tip = t->world_from_tool * truth_tool.tip_in_tool;
    if (auto p = fit_poses.find(t_us); p != fit_poses.end())
      exact_fit.Add(p->second * truth_tool.tip_in_tool - tip);
    if (auto p = true_poses.find(t_us); p != true_poses.end()) {
      exact.Add(p->second * truth_tool.tip_in_tool - tip);
      exact_solved_tip.Add(p->second * solved_tool.tip_in_tool - tip);
    }
    if (auto p = solved_poses.find(t_us); p != solved_poses.end()) {
      cams.Add(p->second * truth_tool.tip_in_tool - tip);
      cams_aligned.Add(correction * (p->second * truth_tool.tip_in_tool) - tip);
      all.Add(p->second * solved_tool.tip_in_tool - tip);
      workflow_tips.push_back(p->second * solved_tool.tip_in_tool);
      workflow_truth.push_back(tip);
    }
  }
  PrintCramerRaoFloor(truth_at, truth_calibration, truth_tool, noise_px);
  exact_fit.Print("true cameras, true tip, triangulate + rigid fit");
  exact.Print("true cameras, true tip (centroids + estimator)");
  exact_solved_tip.Print("true cameras, solved tip (+ pivot)");
  cams_aligned.Print("solved cameras moved onto the true world, true tip (+ wand)");
  cams.Print("solved cameras, true tip (+ wand + frame)");
  all.Print("solved cameras, solved tip (the workflow)");
  std::printf("  %-58s %5zu poses  RMS %.3f mm\n",
              "the workflow, tip path rigidly aligned to the truth's", workflow_tips.size(),
              RmsDistance(RigidlyAligned(workflow_tips, workflow_truth), workflow_truth));
  if (!frame_path.empty()) {
    FrameShare(OrDie(core::LoadPointSet(frame_path), frame_path), frame_error_mm, workflow_truth);
  }
  return 0;
}
