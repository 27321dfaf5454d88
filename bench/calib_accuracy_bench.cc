// Tip accuracy reached by the station's calibration (simulated chessboard
// intrinsics + wand bundle adjustment + world from the calibration frame)
// against the perfect-calibration floor and the thesis' 12-point DLT, all in
// one run on the shared synthetic rig with the thesis probe.
//   calib_accuracy_bench [--poses N] [--noise PX] [--corner-noise PX] [--seed S]
//                        [--focal PX] [--board-views N] [--wand-instants N]
//                        [--frame-captures K] [--refine-intrinsics] [--exact-intrinsics]
#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "bench/thesis_method.h"
#include "calib/intrinsics_calibration.h"
#include "calib/wand_calibration.h"
#include "core/dlt.h"
#include "core/io/clock.h"
#include "core/rigid_fit.h"
#include "core/triangulation.h"
#include "tests/support/synthetic_rig.h"

namespace {

using namespace station;
using bench::Stats;

struct Args {
  int poses = 1000;
  double noise_px = 0.5;         // marker centroid noise
  double corner_noise_px = 0.2;  // chessboard corner noise (cornerSubPix)
  int board_views = 25;
  int wand_instants = 1500;
  double wand_mm = 250.0;
  unsigned seed = 1;
  double focal_px = testing::RigOptions{}.focal_px;
  bool refine_intrinsics = false;  // let the wand bundle adjustment refine them
  bool exact_intrinsics = false;   // diagnostic: wand BA from the true intrinsics
  // The static calibration frame's observations as the mean of this many
  // captures (independent noise assumed: noise / sqrt(K)), for both methods.
  int frame_captures = 1;
  double FrameNoisePx() const { return noise_px / std::sqrt(static_cast<double>(frame_captures)); }
};

// Chessboard corners of `board_views` views of a 9x6 board with 40 mm
// squares held 350-700 mm in front of the camera, tilted up to 45 deg and
// moved across the image so that the corners reach its edges (where the
// distortion is largest). Views with a corner outside the image are redrawn.
std::vector<calib::BoardView> SimulateBoardViews(const core::Intrinsics& in,
                                                 const calib::ChessboardOptions& board,
                                                 const Args& args, std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0), depth(350.0, 700.0);
  std::normal_distribution<double> noise(0.0, args.corner_noise_px);
  const std::vector<Eigen::Vector3d> points = board.BoardPoints();
  const Eigen::Vector3d centre_in_board((board.cols - 1) * board.square_mm / 2,
                                        (board.rows - 1) * board.square_mm / 2, 0.0);
  std::vector<calib::BoardView> views;
  while (static_cast<int>(views.size()) < args.board_views) {
    const double z = depth(rng);
    // Aim anywhere in the image: the board centre's normalised coordinates.
    const Eigen::Vector3d centre(u(rng) * 0.55 * z, u(rng) * 0.3 * z, z);
    const Eigen::Vector3d axis(u(rng), u(rng), 0.2 * u(rng));
    const Eigen::Matrix3d R =
        Eigen::AngleAxisd(0.785 * std::abs(u(rng)), axis.normalized()).toRotationMatrix();
    calib::BoardView view;
    view.source = "sim" + std::to_string(views.size());
    bool inside = true;
    for (const auto& p : points) {
      const auto px = in.ProjectFromCamera(R * (p - centre_in_board) + centre);
      if (!px) {
        inside = false;
        break;
      }
      const Eigen::Vector2d noisy = *px + Eigen::Vector2d(noise(rng), noise(rng));
      if (!in.Contains(noisy)) {
        inside = false;
        break;
      }
      view.corners_px.push_back(noisy);
    }
    if (inside) views.push_back(std::move(view));
  }
  return views;
}

// A wand (markers 1 and 2) waved through the workspace cube: random centres
// in its central 80%, random directions.
std::vector<core::RigidTransform> WandPoses(const testing::Rig& rig, int n, std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-0.4, 0.4), a(-M_PI, M_PI);
  std::vector<core::RigidTransform> poses;
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d axis(a(rng), a(rng), a(rng));
    const Eigen::Matrix3d R = Eigen::AngleAxisd(a(rng), axis.normalized()).toRotationMatrix();
    poses.push_back(
        {R, rig.workspace_centre + rig.workspace_mm * Eigen::Vector3d(u(rng), u(rng), u(rng))});
  }
  return poses;
}

struct CalibrationReport {
  core::Calibration calibration;
  double intrinsics_rms_px = 0;  // worst camera
  double fx_error_pct = 0;       // worst camera
  double wand_rms_px = 0;
  double length_sd_mm = 0;
  double frame_alignment_mm = 0;
  double seconds = 0;
};

// The station's calibration of `rig`, from simulated inputs only.
// Each input draws from its own random stream (seeded from `seed`), so that
// changing one input's size (e.g. --wand-instants) leaves the others as
// they were.
struct Streams {
  explicit Streams(unsigned seed)
      : board(seed * 7919u + 1u),
        wand(seed * 7919u + 2u),
        frame(seed * 7919u + 3u),
        thesis_frame(seed * 7919u + 4u),
        poses(seed * 7919u + 5u) {}
  std::mt19937 board, wand, frame, thesis_frame, poses;
};

std::optional<CalibrationReport> CalibrateStation(const testing::Rig& rig, const Args& args,
                                                  Streams& rng) {
  const auto start = std::chrono::steady_clock::now();
  CalibrationReport report;
  calib::ChessboardOptions board;
  board.square_mm = 40.0;
  std::vector<core::CameraIntrinsicsFile> intrinsics;
  std::vector<std::string> names;
  for (const auto& cam : rig.cameras) {
    const auto views = SimulateBoardViews(cam.intrinsics(), board, args, rng.board);
    auto result =
        calib::CalibrateIntrinsicsFromViews(views, cam.width(), cam.height(), cam.name(), board);
    if (!result.ok()) {
      std::fprintf(stderr, "intrinsics of %s failed: %s\n", cam.name().c_str(),
                   result.error().message.c_str());
      return std::nullopt;
    }
    report.intrinsics_rms_px = std::max(report.intrinsics_rms_px, result->rms_px);
    report.fx_error_pct = std::max(
        report.fx_error_pct,
        100.0 * std::abs(result->camera.intrinsics.K(0, 0) / cam.intrinsics().K(0, 0) - 1.0));
    intrinsics.push_back(result->camera);
    if (args.exact_intrinsics) intrinsics.back().intrinsics = cam.intrinsics();
    names.push_back(cam.name());
  }

  core::ToolDefinition wand;
  wand.name = "wand";
  wand.markers_in_tool = {{1, {0.0, -args.wand_mm / 2, 0.0}}, {2, {0.0, args.wand_mm / 2, 0.0}}};
  const auto frames = testing::RecordTool(rig, wand, WandPoses(rig, args.wand_instants, rng.wand),
                                          args.noise_px, rng.wand);
  calib::WandOptions options;
  options.wand_length_mm = args.wand_mm;
  options.refine_intrinsics = args.refine_intrinsics;
  auto samples = calib::PairWandSamples(frames, names, options);
  if (!samples.ok()) {
    std::fprintf(stderr, "wand pairing failed: %s\n", samples.error().message.c_str());
    return std::nullopt;
  }
  calib::WorldFrameInput world{testing::ThesisFrame(), {}};
  for (const auto& cam : rig.cameras) {
    world.observations.push_back(
        testing::ObservationsOf(cam, world.frame, args.FrameNoisePx(), rng.frame));
  }
  auto result = calib::CalibrateWand(*samples, intrinsics, options, world);
  if (!result.ok()) {
    std::fprintf(stderr, "wand calibration failed: %s\n", result.error().message.c_str());
    return std::nullopt;
  }
  report.calibration = result->calibration;
  for (const auto& c : result->cameras) report.wand_rms_px = std::max(report.wand_rms_px, c.rms_px);
  report.length_sd_mm = result->length_sd_mm;
  report.frame_alignment_mm = result->frame_alignment_rms_mm;
  report.seconds = core::MsSince(start) / 1000.0;
  return report;
}

// Tip error of the project pipeline (undistort, Gauss-Newton triangulation,
// FitTool) with `cameras` on the raw pixels `seen` (per rig camera).
std::optional<double> PipelineTipError(const std::vector<const core::Camera*>& cameras,
                                       const std::vector<std::map<int, Eigen::Vector2d>>& seen,
                                       const core::ToolDefinition& probe,
                                       const core::RigidTransform& pose) {
  std::map<int, Eigen::Vector3d> markers;
  for (const auto& [id, m] : probe.markers_in_tool) {
    std::vector<core::ViewObservation> views;
    for (size_t c = 0; c < cameras.size(); ++c) {
      auto it = seen[c].find(id);
      if (it == seen[c].end()) continue;
      if (auto ideal = cameras[c]->Undistort(it->second); ideal.ok())
        views.push_back({cameras[c]->ideal_projection(), *ideal});
    }
    if (auto t = core::Triangulate(views)) markers[id] = t->point_in_world;
  }
  core::ToolFitOptions loose;
  loose.max_rms_mm = 1e9;  // measure, do not gate
  auto fit = core::FitTool(probe, markers, loose);
  if (!fit) return std::nullopt;
  return (fit->tip_in_world - pose * probe.tip_in_tool).norm();
}

// Diagnostic: `cameras` with their world moved onto the true world by the
// rigid transform that best maps what they reconstruct onto the truth over
// the workspace (noise-free projections of a 9x9x9 grid through the true
// cameras, triangulated with `cameras`). What is left of their tip error is
// the cameras' relative calibration; the rest was the world frame's.
std::optional<std::vector<core::Camera>> AlignedToTruth(
    const testing::Rig& rig, const std::vector<const core::Camera*>& cams) {
  std::vector<Eigen::Vector3d> reconstructed, truth;
  for (int i = 0; i < 9; ++i) {
    for (int j = 0; j < 9; ++j) {
      for (int k = 0; k < 9; ++k) {
        const Eigen::Vector3d X = rig.workspace_centre + 0.8 * rig.workspace_mm *
                                                             (Eigen::Vector3d(i, j, k) / 8.0 -
                                                              Eigen::Vector3d::Constant(0.5));
        std::vector<core::ViewObservation> views;
        for (size_t c = 0; c < cams.size(); ++c) {
          auto px = rig.cameras[c].Project(X);
          if (!px || !rig.cameras[c].Contains(*px)) continue;
          if (auto ideal = cams[c]->Undistort(*px); ideal.ok())
            views.push_back({cams[c]->ideal_projection(), *ideal});
        }
        if (views.size() < 2) continue;
        if (auto t = core::Triangulate(views)) {
          reconstructed.push_back(t->point_in_world);
          truth.push_back(X);
        }
      }
    }
  }
  auto true_from_ours = core::FitRigidTransform(reconstructed, truth);
  if (!true_from_ours.ok()) return std::nullopt;
  std::vector<core::Camera> out;
  for (const core::Camera* c : cams) {
    out.push_back(core::Camera::FromModel(c->name(), c->intrinsics(),
                                          c->camera_from_world() * true_from_ours->Inverse()));
  }
  return out;
}

struct RigResult {
  int cameras = 0;
  Stats floor, exact, thesis, ours, ours_aligned;
  CalibrationReport calibration;
};

std::optional<RigResult> RunRig(int num_cameras, const Args& args) {
  Streams rng(args.seed * 16u + static_cast<unsigned>(num_cameras));
  const testing::Rig rig =
      testing::MakeRig({.num_cameras = num_cameras, .focal_px = args.focal_px});
  const core::ToolDefinition probe = core::ThesisProbe();
  RigResult out;
  out.cameras = num_cameras;
  auto calibration = CalibrateStation(rig, args, rng);
  if (!calibration) return std::nullopt;
  out.calibration = *calibration;
  std::vector<const core::Camera*> exact, ours;
  for (const auto& cam : rig.cameras) {
    exact.push_back(&cam);
    const core::Camera* c = out.calibration.calibration.Find(cam.name());
    if (!c) return std::nullopt;
    ours.push_back(c);
  }
  const auto aligned = AlignedToTruth(rig, ours);
  if (!aligned) return std::nullopt;
  std::vector<const core::Camera*> ours_aligned;
  for (const auto& c : *aligned) ours_aligned.push_back(&c);
  // The thesis' calibration: a DLT per camera from its 12 frame markers.
  const core::PointSet frame = testing::ThesisFrame();
  std::vector<core::Matrix34d> thesis_P;
  for (const auto& cam : rig.cameras) {
    std::vector<Eigen::Vector3d> X;
    std::vector<Eigen::Vector2d> x;
    for (const auto& [id, px] :
         testing::ObservePoints(cam, frame.points, args.FrameNoisePx(), rng.thesis_frame)) {
      X.push_back(frame.points.at(id));
      x.push_back(px);
    }
    auto dlt = core::CalibrateDlt(X, x);
    if (!dlt.ok()) return std::nullopt;
    thesis_P.push_back(dlt->P);
  }

  for (int n = 0; n < args.poses; ++n) {
    const core::RigidTransform pose = testing::RandomToolPose(rig, rng.poses);
    std::vector<std::map<int, Eigen::Vector2d>> seen;
    for (const auto& cam : rig.cameras)
      seen.push_back(testing::ObserveMarkers(cam, probe, pose, args.noise_px, rng.poses));
    bool all = true;
    for (const auto& s : seen) all = all && s.size() == probe.markers_in_tool.size();
    if (!all) continue;  // same poses for every method: all markers in every view
    const Eigen::Vector3d tip = pose * probe.tip_in_tool;
    out.floor.Add(testing::TipErrorFloorMm(rig.cameras, probe, pose, args.noise_px));
    if (auto e = PipelineTipError(exact, seen, probe, pose)) out.exact.Add(*e);
    if (auto e = PipelineTipError(ours, seen, probe, pose)) out.ours.Add(*e);
    if (auto e = PipelineTipError(ours_aligned, seen, probe, pose)) out.ours_aligned.Add(*e);
    // Thesis: the first two cameras, linear reconstruction, Kabsch.
    std::vector<Eigen::Vector3d> model, measured;
    for (const auto& [id, m] : probe.markers_in_tool) {
      model.push_back(m);
      measured.push_back(
          bench::ThesisReconstruct({thesis_P[0], thesis_P[1]}, {seen[0].at(id), seen[1].at(id)}));
    }
    out.thesis.Add((bench::Kabsch(model, measured) * probe.tip_in_tool - tip).norm());
  }
  return out;
}

bool ParseArgs(int argc, char** argv, Args* args) {
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--help" || a == "-h") {
      std::printf(
          "usage: calib_accuracy_bench [--poses N] [--noise PX] [--corner-noise PX] [--seed S]\n"
          "                            [--focal PX] [--board-views N] [--wand-instants N]\n"
          "                            [--frame-captures K] [--refine-intrinsics]\n"
          "                            [--exact-intrinsics]\n"
          "  --focal PX           rig focal length (default %.0f; a Pi Camera V2 binned to\n"
          "                       1920x1080 from its full field of view: 1593)\n"
          "  --frame-captures K   the calibration frame's pixels are the mean of K captures\n"
          "                       (noise / sqrt(K)), for our method and the thesis'\n"
          "  --refine-intrinsics  the wand bundle adjustment refines the intrinsics too\n"
          "  --exact-intrinsics   diagnostic: the wand calibration starts from the true\n"
          "                       intrinsics instead of the chessboard's\n",
          testing::RigOptions{}.focal_px);
      std::exit(0);
    }
    if (a == "--refine-intrinsics") {
      args->refine_intrinsics = true;
      continue;
    }
    if (a == "--exact-intrinsics") {
      args->exact_intrinsics = true;
      continue;
    }
    if (i + 1 >= argc) {
      std::fprintf(stderr, "calib_accuracy_bench: %s needs a value\n", a.c_str());
      return false;
    }
    const char* v = argv[++i];
    if (a == "--poses") {
      args->poses = std::atoi(v);
    } else if (a == "--noise") {
      args->noise_px = std::atof(v);
    } else if (a == "--corner-noise") {
      args->corner_noise_px = std::atof(v);
    } else if (a == "--focal") {
      args->focal_px = std::atof(v);
    } else if (a == "--frame-captures") {
      args->frame_captures = std::max(1, std::atoi(v));
    } else if (a == "--board-views") {
      args->board_views = std::atoi(v);
    } else if (a == "--wand-instants") {
      args->wand_instants = std::atoi(v);
    } else if (a == "--seed") {
      args->seed = static_cast<unsigned>(std::atoi(v));
    } else {
      std::fprintf(stderr, "calib_accuracy_bench: unknown option %s\n", a.c_str());
      return false;
    }
  }
  return true;
}

}  // namespace

int main(int argc, char** argv) {
  Args args;
  if (!ParseArgs(argc, argv, &args)) return 2;
  std::printf(
      "Synthetic rig: cameras 1920x1080, f %.0f px, at 750 mm, Pi Camera V2-like distortion, %.2f "
      "px centroid noise,\nthesis probe (tip ~200 mm from its markers), %d random poses over the "
      "50 cm "
      "workspace (seed %u).\nOur calibration: %d simulated 9x6 chessboard views per camera "
      "(%.2f px corner noise),\n%d-instant wand recording (%.0f mm), world from the 12-point "
      "frame (%d capture%s).%s%s\n\n",
      args.focal_px, args.noise_px, args.poses, args.seed, args.board_views, args.corner_noise_px,
      args.wand_instants, args.wand_mm, args.frame_captures,
      args.frame_captures == 1 ? "" : "s averaged",
      args.refine_intrinsics ? "\nThe wand bundle adjustment refines the intrinsics." : "",
      args.exact_intrinsics ? "\nDIAGNOSTIC: the wand calibration starts from the true intrinsics."
                            : "");
  std::vector<RigResult> results;
  for (int cams : {2, 4}) {
    auto r = RunRig(cams, args);
    if (!r) {
      std::fprintf(stderr, "calib_accuracy_bench: %d-camera run failed\n", cams);
      return 1;
    }
    results.push_back(std::move(*r));
  }
  for (const auto& r : results) {
    const auto& c = r.calibration;
    std::printf(
        "%d cameras: intrinsics RMS <= %.3f px, |fx error| <= %.3f%%; wand BA RMS <= %.3f px, "
        "length SD %.3f mm; frame alignment %.3f mm; calibration %.1f s\n",
        r.cameras, c.intrinsics_rms_px, c.fx_error_pct, c.wand_rms_px, c.length_sd_mm,
        c.frame_alignment_mm, c.seconds);
  }
  std::printf("\n%-56s %5s %7s %10s %8s\n", "method", "cams", "poses", "tip RMS mm", "p95 mm");
  auto row = [](const char* name, int cams, const Stats& s) {
    std::printf("%-56s %5d %7zu %10.3f %8.3f\n", name, cams, s.errors.size(), s.Rms(), s.P95());
  };
  for (const auto& r : results) {
    row("(a) Cramer-Rao floor (exact calibration)", r.cameras, r.floor);
    row("(a) pipeline with the exact cameras", r.cameras, r.exact);
    row("(b) thesis: 12-point DLT + 2-view linear + Kabsch", r.cameras, r.thesis);
    row("(c) ours: chessboard intrinsics + wand BA + frame", r.cameras, r.ours);
    row("(d) diagnostic: (c) with its world aligned to the truth", r.cameras, r.ours_aligned);
  }
  std::printf("\n");
  for (const auto& r : results) {
    std::printf(
        "%d cameras: (c)/(a) exact = %.2f, (c)/(a) Cramer-Rao = %.2f, (d)/(a) Cramer-Rao = %.2f, "
        "(b)/(c) = %.1fx\n",
        r.cameras, r.ours.Rms() / r.exact.Rms(), r.ours.Rms() / r.floor.Rms(),
        r.ours_aligned.Rms() / r.floor.Rms(), r.thesis.Rms() / r.ours.Rms());
  }
  std::printf(
      "targets (issue 6): 2 cameras (c) RMS <= 0.6 mm, p95 <= 1.0 mm, within ~20%% of (a); (b) "
      "10+ mm; 4 cameras (c) <= 0.35 mm\n");
  return 0;
}
