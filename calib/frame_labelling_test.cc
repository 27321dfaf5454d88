// The world frame from a simulated recording of the calibration frame:
// ground truth is the synthetic rig in the frame's world, the calibration
// given is the same rig in an arbitrary world (as a wand solve leaves it).
#include "calib/frame_labelling.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cstdio>
#include <random>

#include "core/rigid_fit.h"
#include "tests/support/synthetic_rig.h"

namespace station::calib {
namespace {

using testing::CalibRigCameras;
using testing::ThesisFrame;

// An arbitrary old world: the rig seen from camera 0 shifted and turned.
core::RigidTransform WorldFromOld() {
  return {Eigen::AngleAxisd(0.7, Eigen::Vector3d(0.3, -0.5, 0.8).normalized()).toRotationMatrix(),
          Eigen::Vector3d(120.0, -340.0, 55.0)};
}

core::Calibration InOldWorld(const std::vector<core::Camera>& truth) {
  core::Calibration cal;
  for (const auto& c : truth) {
    cal.cameras.push_back(core::Camera::FromModel(c.name(), c.intrinsics(),
                                                  c.camera_from_world() * WorldFromOld(), 0.3));
  }
  return cal;
}

struct RecordingSpec {
  int instants = 40;
  double noise_px = 0.5;
  std::vector<int> hidden_ids;                // frame points no camera sees
  std::vector<Eigen::Vector3d> extra_points;  // stray blobs (world mm)
  double drift_mm_per_instant = 0.0;          // the frame moving along +x
  int cameras_recorded = -1;                  // all when < 0
};

// Frame messages of every camera at each instant: the frame's points (and
// the extra blobs) as same-coloured markers (id 0), in shuffled order.
std::vector<core::FrameMessage> Record(const std::vector<core::Camera>& truth,
                                       const core::PointSet& frame, const RecordingSpec& spec,
                                       unsigned seed) {
  std::mt19937 rng(seed);
  std::vector<core::FrameMessage> out;
  const size_t cams =
      spec.cameras_recorded < 0 ? truth.size() : static_cast<size_t>(spec.cameras_recorded);
  for (int i = 0; i < spec.instants; ++i) {
    std::map<int, Eigen::Vector3d> points;
    for (const auto& [id, p] : frame.points) {
      if (std::count(spec.hidden_ids.begin(), spec.hidden_ids.end(), id)) continue;
      points[id] = p + Eigen::Vector3d(spec.drift_mm_per_instant * i, 0, 0);
    }
    for (size_t e = 0; e < spec.extra_points.size(); ++e)
      points[1000 + static_cast<int>(e)] = spec.extra_points[e];
    for (size_t c = 0; c < cams; ++c) {
      core::FrameMessage f;
      f.camera = truth[c].name();
      f.seq = i;
      f.t_us = 1'000'000 + i * 33'333 + static_cast<int64_t>(c) * 3'000;
      for (const auto& [id, px] : testing::ObservePoints(truth[c], points, spec.noise_px, rng))
        f.markers.push_back({0, px.x(), px.y(), 40.0});
      std::shuffle(f.markers.begin(), f.markers.end(), rng);
      out.push_back(std::move(f));
    }
  }
  return out;
}

double MaxCentreErrorMm(const core::Calibration& got, const std::vector<core::Camera>& truth) {
  double worst = 0;
  for (size_t c = 0; c < truth.size(); ++c)
    worst = std::max(worst, (got.cameras[c].CentreInWorld() - truth[c].CentreInWorld()).norm());
  return worst;
}

// 2 and 3 cameras, 0.5 px noise, 120 stills (4 s at 30 fps): the cameras
// come back in the frame's world within 0.5 mm (the frame's 12 points over
// 30 cm fix the rotation to ~0.02 deg, 0.35 mm at the cameras' 1 m), the
// frame points align to their noise. A single still instant's point is
// ~0.7 mm off in depth with two cameras.
TEST(CalibrateWorldFromRecording, RecoversTheFrameWorld) {
  for (int n : {2, 3}) {
    SCOPED_TRACE("cameras " + std::to_string(n));
    const auto truth = CalibRigCameras(n);
    RecordingSpec spec;
    spec.instants = 120;
    auto result = CalibrateWorldFromRecording(Record(truth, ThesisFrame(), spec, 7),
                                              InOldWorld(truth), ThesisFrame(), {});
    ASSERT_TRUE(result.ok()) << result.error().message;
    EXPECT_GE(result->stills_used, 110);
    std::printf("%d cameras: centre error max %.3f mm, alignment RMS %.3f mm\n", n,
                MaxCentreErrorMm(result->calibration, truth), result->alignment_rms_mm);
    EXPECT_TRUE(result->missing_ids.empty());
    EXPECT_EQ(result->extra_blobs, 0);
    EXPECT_LT(MaxCentreErrorMm(result->calibration, truth), 0.5);
    EXPECT_LT(result->alignment_rms_mm, 0.15);
    EXPECT_NEAR(result->frame_scale, 1.0, 1e-3);
    for (size_t c = 0; c < truth.size(); ++c) {
      EXPECT_LT(core::RotationAngleDeg(result->calibration.cameras[c].camera_from_world().rotation,
                                       truth[c].camera_from_world().rotation),
                0.03);
    }
    for (const auto& [id, sd] : result->point_sd_mm) EXPECT_LT(sd, 1.0) << id;
  }
}

// One frame point hidden and one stray blob in the volume: still labelled,
// the missing id and the extra blob reported.
TEST(CalibrateWorldFromRecording, MissingAndExtraBlob) {
  const auto truth = CalibRigCameras(3);
  RecordingSpec spec;
  spec.hidden_ids = {5};
  spec.extra_points = {testing::WorkspaceCentre() + Eigen::Vector3d(30, 40, 80)};
  auto result = CalibrateWorldFromRecording(Record(truth, ThesisFrame(), spec, 8),
                                            InOldWorld(truth), ThesisFrame(), {});
  ASSERT_TRUE(result.ok()) << result.error().message;
  EXPECT_EQ(result->missing_ids, std::vector<int>{5});
  EXPECT_EQ(result->extra_blobs, 1);
  EXPECT_EQ(result->points_in_old_world.size(), 11u);
  EXPECT_LT(MaxCentreErrorMm(result->calibration, truth), 0.5);
}

TEST(CalibrateWorldFromRecording, OneCameraIsAnError) {
  const auto truth = CalibRigCameras(2);
  RecordingSpec spec;
  spec.cameras_recorded = 1;
  auto result = CalibrateWorldFromRecording(Record(truth, ThesisFrame(), spec, 9),
                                            InOldWorld(truth), ThesisFrame(), {});
  ASSERT_FALSE(result.ok());
  EXPECT_NE(result.error().message.find("1 camera(s)"), std::string::npos)
      << result.error().message;
}

TEST(CalibrateWorldFromRecording, TooFewStillsAndMovingFrame) {
  const auto truth = CalibRigCameras(2);
  RecordingSpec spec;
  spec.instants = 20;
  auto few = CalibrateWorldFromRecording(Record(truth, ThesisFrame(), spec, 10), InOldWorld(truth),
                                         ThesisFrame(), {});
  ASSERT_FALSE(few.ok());
  EXPECT_NE(few.error().message.find("30 still ones needed"), std::string::npos)
      << few.error().message;
  // Moving 0.5 mm per frame: labelled everywhere, still nowhere long enough.
  spec.instants = 40;
  spec.drift_mm_per_instant = 0.5;
  auto moving = CalibrateWorldFromRecording(Record(truth, ThesisFrame(), spec, 11),
                                            InOldWorld(truth), ThesisFrame(), {});
  ASSERT_FALSE(moving.ok());
  EXPECT_NE(moving.error().message.find("the frame moved"), std::string::npos)
      << moving.error().message;
}

// A frame with a twofold symmetry (a rectangle and its centre raised):
// a rotation by 180 deg maps it onto itself, so its labelling is ambiguous.
TEST(CalibrateWorldFromRecording, SymmetricFrameIsAmbiguous) {
  core::PointSet frame;
  const Eigen::Vector3d c = testing::WorkspaceCentre();
  frame.points[1] = c + Eigen::Vector3d(-100, -60, 0);
  frame.points[2] = c + Eigen::Vector3d(100, -60, 0);
  frame.points[3] = c + Eigen::Vector3d(100, 60, 0);
  frame.points[4] = c + Eigen::Vector3d(-100, 60, 0);
  frame.points[5] = c + Eigen::Vector3d(0, 0, 50);
  const auto truth = CalibRigCameras(3);
  auto result =
      CalibrateWorldFromRecording(Record(truth, frame, {}, 12), InOldWorld(truth), frame, {});
  ASSERT_FALSE(result.ok());
  EXPECT_EQ(result.error().message.rfind("labelling is ambiguous: ", 0), 0u)
      << result.error().message;
}

TEST(LabelFramePoints, TooFewPointsAndShuffledLabels) {
  const core::PointSet frame = ThesisFrame();
  std::vector<Eigen::Vector3d> points;
  std::vector<int> truth_ids;
  for (const auto& [id, p] : frame.points) {
    points.push_back(WorldFromOld().Inverse() * p);
    truth_ids.push_back(id);
  }
  std::mt19937 rng(3);
  std::vector<size_t> order(points.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::shuffle(order.begin(), order.end(), rng);
  std::vector<Eigen::Vector3d> shuffled;
  for (size_t i : order) shuffled.push_back(points[i]);
  auto labelled = LabelFramePoints(shuffled, frame, 2.0, 4);
  ASSERT_TRUE(labelled.ok()) << labelled.error().message;
  ASSERT_EQ(labelled->point_of_id.size(), 12u);
  for (const auto& [id, p] : labelled->point_of_id) EXPECT_EQ(truth_ids[order[p]], id);
  EXPECT_LT(labelled->rms_mm, 1e-6);
  // Three points cannot label a 12-point frame (4 needed).
  shuffled.resize(3);
  auto few = LabelFramePoints(shuffled, frame, 2.0, 4);
  ASSERT_FALSE(few.ok());
  EXPECT_NE(few.error().message.find("too few frame points labelled"), std::string::npos);
}

// A marker seen as two blobs 1.2 mm apart (split, or matched twice across
// cameras), neither nearer its true place: two labellings of 12 points
// that place the frame alike are one labelling, not an ambiguity.
TEST(LabelFramePoints, ADoubledBlobIsAnExtraPointNotAnAmbiguity) {
  const core::PointSet frame = ThesisFrame();
  std::vector<Eigen::Vector3d> points;
  std::vector<int> truth_ids;
  for (const auto& [id, p] : frame.points) {
    const Eigen::Vector3d x = WorldFromOld().Inverse() * p;
    if (id == 4) {
      points.push_back(x + Eigen::Vector3d(0.6, 0, 0));
      points.push_back(x - Eigen::Vector3d(0.6, 0, 0));
      truth_ids.push_back(id);
    } else {
      points.push_back(x);
    }
    truth_ids.push_back(id);
  }
  auto labelled = LabelFramePoints(points, frame, 2.0, 4);
  ASSERT_TRUE(labelled.ok()) << labelled.error().message;
  ASSERT_EQ(labelled->point_of_id.size(), 12u);
  for (const auto& [id, p] : labelled->point_of_id) EXPECT_EQ(truth_ids[p], id);
  EXPECT_EQ(labelled->extra_points, 1);
  EXPECT_LT(labelled->rms_mm, 0.2);
}

// The L-shaped ground plane: origin and axes from the three markers, the
// cameras on +z; equal arms (mirror-ambiguous by distances alone) are
// resolved by the cameras' side.
TEST(CalibrateWorldFromRecording, GroundPlaneSquare) {
  for (double y_arm : {150.0, 200.0}) {
    SCOPED_TRACE("y arm " + std::to_string(y_arm));
    GroundPlane gp;
    gp.x_arm_mm = 200.0;
    gp.y_arm_mm = y_arm;
    gp.marker_height_mm = 8.0;
    const core::PointSet frame = gp.Frame();
    // The square lies in the truth world's z = 0 near the workspace centre:
    // the truth world is shifted so that its origin is the square's corner.
    const Eigen::Vector3d corner = testing::WorkspaceCentre() - Eigen::Vector3d(100, 80, 0);
    const core::RigidTransform frame_from_rig{Eigen::Matrix3d::Identity(),
                                              -Eigen::Vector3d(corner.x(), corner.y(), 0.0)};
    std::vector<core::Camera> truth;
    for (const auto& c : CalibRigCameras(3)) {
      truth.push_back(core::Camera::FromModel(c.name(), c.intrinsics(),
                                              c.camera_from_world() * frame_from_rig.Inverse()));
    }
    FrameCaptureOptions options;
    options.ground_plane = true;
    auto result = CalibrateWorldFromRecording(Record(truth, frame, {}, 13), InOldWorld(truth),
                                              frame, options);
    ASSERT_TRUE(result.ok()) << result.error().message;
    EXPECT_LT(MaxCentreErrorMm(result->calibration, truth), 2.0);
    EXPECT_GT(result->calibration.cameras[0].CentreInWorld().z(), 0.0);
    EXPECT_LT(result->alignment_rms_mm, 0.3);
  }
}

// The frame as a technician has it: each coordinate of frame.json measured
// to +-0.5 mm (uniform), 40 stills at 0.5 px. The world's error, taken over
// a 250 mm workspace cube about the frame, against the truth: the rigid
// least-squares fit stays within 10% of what the measured frame costs at
// best (the exact points fitted to it), the maximum-likelihood alignment
// (frame.json held exact, each point weighed by its pixel information) is
// worse. Seeded trials; the seed is in the trace.
TEST(CalibrateWorldFromRecording, RigidFitIsBestForAMeasuredFrame) {
  const core::PointSet truth_frame = ThesisFrame();
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  for (const auto& [id, p] : truth_frame.points) centroid += p;
  centroid /= static_cast<double>(truth_frame.points.size());
  std::vector<Eigen::Vector3d> workspace;  // world mm
  for (int i = 0; i < 27; ++i)
    workspace.push_back(centroid + 125.0 * Eigen::Vector3d(i % 3 - 1, i / 3 % 3 - 1, i / 9 - 1));
  // The squared world error of world_from_old over the workspace.
  const auto sum2 = [&](const core::RigidTransform& world_from_old) {
    double s = 0;
    for (const auto& w : workspace)
      s += (world_from_old * (WorldFromOld().Inverse() * w) - w).squaredNorm();
    return s;
  };
  for (int n : {2, 3}) {
    const auto truth = CalibRigCameras(n);
    double floor2 = 0, rigid2 = 0, ml2 = 0;
    constexpr int kTrials = 16;
    for (int trial = 0; trial < kTrials; ++trial) {
      const unsigned seed = 100 + static_cast<unsigned>(trial);
      SCOPED_TRACE("cameras " + std::to_string(n) + ", seed " + std::to_string(seed));
      std::mt19937 rng(seed);
      std::uniform_real_distribution<double> calliper(-0.5, 0.5);
      core::PointSet measured = truth_frame;
      std::vector<Eigen::Vector3d> exact, given;
      for (auto& [id, p] : measured.points) {
        exact.push_back(WorldFromOld().Inverse() * p);
        p += Eigen::Vector3d(calliper(rng), calliper(rng), calliper(rng));
        given.push_back(p);
      }
      const auto best = core::FitRigidTransform(exact, given);
      ASSERT_TRUE(best.ok());
      floor2 += sum2(*best);
      const auto recording = Record(truth, truth_frame, {}, seed);
      for (auto method :
           {FrameAlignmentMethod::kRigidLeastSquares, FrameAlignmentMethod::kMaximumLikelihood}) {
        FrameCaptureOptions options;
        options.alignment = method;
        auto result = CalibrateWorldFromRecording(recording, InOldWorld(truth), measured, options);
        ASSERT_TRUE(result.ok()) << result.error().message;
        (method == FrameAlignmentMethod::kRigidLeastSquares ? rigid2 : ml2) +=
            sum2(result->world_from_old);
      }
    }
    const double count = static_cast<double>(kTrials * workspace.size());
    const double floor = std::sqrt(floor2 / count), rigid = std::sqrt(rigid2 / count),
                 ml = std::sqrt(ml2 / count);
    std::printf(
        "%d cameras, frame +-0.5 mm: world error RMS at best %.3f mm, rigid fit %.3f mm, "
        "maximum likelihood %.3f mm\n",
        n, floor, rigid, ml);
    EXPECT_LT(rigid, 1.1 * floor) << n << " cameras";
    EXPECT_LT(rigid, ml) << n << " cameras";
  }
}

// The method's names, and a clear error for others.
TEST(ParseFrameAlignmentMethod, NamesAndError) {
  EXPECT_EQ(*ParseFrameAlignmentMethod("rigid"), FrameAlignmentMethod::kRigidLeastSquares);
  EXPECT_EQ(*ParseFrameAlignmentMethod("ml"), FrameAlignmentMethod::kMaximumLikelihood);
  const auto bad = ParseFrameAlignmentMethod("umeyama");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.error().message.find("expected rigid or ml, got 'umeyama'"), std::string::npos);
}

TEST(ParseGroundPlane, ReadsAndRejects) {
  auto g = ParseGroundPlane(R"({"x_arm_mm": 250, "y_arm_mm": 200, "marker_height_mm": 7})", "gp");
  ASSERT_TRUE(g.ok()) << g.error().message;
  EXPECT_EQ(g->origin_id, 1);
  EXPECT_DOUBLE_EQ(g->Frame().points.at(2).x(), 250.0);
  EXPECT_DOUBLE_EQ(g->Frame().points.at(3).z(), 7.0);
  EXPECT_FALSE(ParseGroundPlane(R"({"x_arm_mm": 250})", "gp").ok());
  EXPECT_FALSE(ParseGroundPlane(R"({"x_arm_mm": 250, "y_arm_mm": -1})", "gp").ok());
  EXPECT_FALSE(ParseGroundPlane(R"({"x_arm_mm": 1, "y_arm_mm": 1, "x_id": 1})", "gp").ok());
  EXPECT_FALSE(ParseGroundPlane("[", "gp").ok());
}

}  // namespace
}  // namespace station::calib
