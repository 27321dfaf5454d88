// The `sim:` source: spec parsing, ground truth files, and the rendered
// geometry against the camera model.
#include "pi-agent/synthetic_source.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>

#include "core/io/file_io.h"
#include "pi-agent/segmenter.h"

namespace station::agent {
namespace {

std::string TestData(const std::string& name) {
  const char* root = std::getenv("STATION_SOURCE_DIR");
  return std::string(root ? root : ".") + "/pi-agent/testdata/" + name;
}

TEST(ParseSimSpec, DefaultsAndKeys) {
  auto d = ParseSimSpec("sim:");
  ASSERT_TRUE(d.ok());
  EXPECT_EQ(d->path, PathKind::kFigure8);
  EXPECT_EQ(d->frames, 0);
  EXPECT_DOUBLE_EQ(d->fps, 30);
  auto s = ParseSimSpec(
      "sim:calibration=a.json,camera=right,path=random,seed=9,fps=25,frames=100,noise=1.5,"
      "distance=450,clutter=3,decoys=0,light=0,gt=truth.jsonl,width=800,height=600");
  ASSERT_TRUE(s.ok()) << s.error().message;
  EXPECT_EQ(s->calibration, "a.json");
  EXPECT_EQ(s->camera, "right");
  EXPECT_EQ(s->path, PathKind::kRandom);
  EXPECT_EQ(s->seed, 9u);
  EXPECT_EQ(s->frames, 100);
  EXPECT_DOUBLE_EQ(s->noise, 1.5);
  EXPECT_DOUBLE_EQ(s->distance_mm, 450);
  EXPECT_EQ(s->gt, "truth.jsonl");
  EXPECT_EQ(s->width, 800);
}

TEST(ParseSimSpec, BadSpecsNameTheKey) {
  const auto error = [](const std::string& spec) {
    auto s = ParseSimSpec(spec);
    return s.ok() ? std::string("(accepted)") : s.error().message;
  };
  EXPECT_NE(error("sim:noise=abc").find("noise"), std::string::npos);
  EXPECT_NE(error("sim:noise=-1").find("noise"), std::string::npos);
  EXPECT_NE(error("sim:fps=0").find("fps"), std::string::npos);
  EXPECT_NE(error("sim:path=circle").find("figure8"), std::string::npos);
  EXPECT_NE(error("sim:colour=red").find("unknown key 'colour'"), std::string::npos);
  EXPECT_NE(error("sim:frames").find("key=value"), std::string::npos);
  EXPECT_NE(error("sim:frames=1.5").find("integer"), std::string::npos);
  EXPECT_NE(error("camera").find("sim:"), std::string::npos);
}

TEST(SyntheticFrameSource, FiniteRunWritesGroundTruth) {
  const auto dir =
      std::filesystem::temp_directory_path() / ("sim_gt_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string gt = (dir / "truth.jsonl").string();
  {
    auto spec = ParseSimSpec("sim:width=320,height=240,frames=3,decoys=0,gt=" + gt);
    ASSERT_TRUE(spec.ok());
    auto source = SyntheticFrameSource::Create(*spec, SourceOptions{});
    ASSERT_TRUE(source.ok()) << source.error().message;
    for (int i = 0; i < 3; ++i) {
      auto f = (*source)->Next();
      ASSERT_TRUE(f.ok() && f->has_value());
      EXPECT_EQ((*f)->index, i);
      EXPECT_EQ((*f)->bgr.cols, 320);
    }
    auto end = (*source)->Next();
    ASSERT_TRUE(end.ok());
    EXPECT_FALSE(end->has_value());
    EXPECT_FALSE(std::filesystem::exists(gt)) << "ground truth must appear only when complete";
  }
  std::ifstream in(gt);
  std::string line;
  int lines = 0;
  while (std::getline(in, line)) {
    const auto j = nlohmann::json::parse(line);
    EXPECT_EQ(j["seq"], lines);
    EXPECT_EQ(j["markers"].size(), 4u);
    EXPECT_EQ(j["world_from_tool"]["rotation"].size(), 4u);
    ++lines;
  }
  EXPECT_EQ(lines, 3);
  std::filesystem::remove_all(dir);
}

TEST(SyntheticFrameSource, CalibrationCamerasAndErrors) {
  auto spec =
      ParseSimSpec("sim:calibration=" + TestData("calibration.json") + ",camera=right,frames=1");
  ASSERT_TRUE(spec.ok());
  auto source = SyntheticFrameSource::Create(*spec, SourceOptions{});
  ASSERT_TRUE(source.ok()) << source.error().message;
  EXPECT_EQ((*source)->width(), 640);
  EXPECT_EQ((*source)->renderer().camera().name(), "right");
  // Every marker of the probe is in view of the camera it was placed for.
  auto f = (*source)->Next();
  ASSERT_TRUE(f.ok() && f->has_value());

  spec->camera = "middle";
  auto missing = SyntheticFrameSource::Create(*spec, SourceOptions{});
  ASSERT_FALSE(missing.ok());
  EXPECT_NE(missing.error().message.find("no camera named 'middle'"), std::string::npos);
  spec->camera = "dlt";
  auto dlt = SyntheticFrameSource::Create(*spec, SourceOptions{});
  ASSERT_FALSE(dlt.ok());
  EXPECT_NE(dlt.error().message.find("DLT"), std::string::npos);
  spec->calibration = TestData("no-such.json");
  auto none = SyntheticFrameSource::Create(*spec, SourceOptions{});
  ASSERT_FALSE(none.ok());
  EXPECT_NE(none.error().message.find("no-such.json"), std::string::npos);
}

TEST(SyntheticFrameSource, CamerasOfOneRigRenderTheSameWorldPose) {
  // Two agents (left, right) of one calibration, same seed and path: the
  // ground truth pose per frame is identical and every marker is in view of
  // both cameras, so the server can triangulate them.
  std::vector<nlohmann::json> lines[2];
  const auto dir =
      std::filesystem::temp_directory_path() / ("sim_rig_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const char* names[2] = {"left", "right"};
  for (int k = 0; k < 2; ++k) {
    const std::string gt = (dir / (std::string(names[k]) + ".jsonl")).string();
    {
      auto spec = ParseSimSpec("sim:calibration=" + TestData("calibration.json") +
                               ",camera=" + names[k] + ",frames=5,seed=4,noise=0,gt=" + gt);
      ASSERT_TRUE(spec.ok());
      auto source = SyntheticFrameSource::Create(*spec, SourceOptions{});
      ASSERT_TRUE(source.ok()) << source.error().message;
      for (int i = 0; i < 5; ++i) ASSERT_TRUE((*source)->Next().ok());
    }
    std::ifstream in(gt);
    std::string line;
    while (std::getline(in, line)) lines[k].push_back(nlohmann::json::parse(line));
  }
  ASSERT_EQ(lines[0].size(), 5u);
  ASSERT_EQ(lines[1].size(), 5u);
  for (size_t i = 0; i < 5; ++i) {
    EXPECT_EQ(lines[0][i]["world_from_tool"], lines[1][i]["world_from_tool"]) << "frame " << i;
    for (int k = 0; k < 2; ++k) {
      for (const auto& m : lines[k][i]["markers"])
        EXPECT_TRUE(m["in_image"].get<bool>()) << names[k] << " frame " << i;
    }
  }
  std::filesystem::remove_all(dir);
}

TEST(SceneRenderer, SilhouetteCentreMatchesTheExactConic) {
  // Without distortion a sphere's image is an ellipse (a conic section of
  // its tangent cone). Along the radial direction it spans the angles
  // theta -+ alpha (alpha = asin(R / D)), so its centre, which is also its
  // centroid, lies at f (tan(theta + alpha) + tan(theta - alpha)) / 2 from
  // the principal point, not at f tan(theta), the projected centre.
  core::Intrinsics in;
  in.width = 640;
  in.height = 480;
  in.K << 500, 0, 320, 0, 500, 240, 0, 0, 1;
  const core::Camera camera = core::Camera::FromModel("c", in, core::RigidTransform::Identity());
  SceneOptions options;
  options.noise_sigma = 0;
  options.clutter = 0;
  options.supersample = 8;
  const SceneRenderer renderer(camera, options);
  for (double x_mm : {0.0, 60.0, 140.0}) {
    Sphere s;
    s.id = 1;
    s.radius_mm = 10;
    s.centre_in_world = Eigen::Vector3d(x_mm, 0.5 * x_mm, 300);
    s.bgr = MarkerColour(1);
    std::vector<MarkerTruth> truth;
    renderer.Render({s}, 1.0, 0, 0, &truth);
    ASSERT_EQ(truth.size(), 1u);
    const double dist = s.centre_in_world.norm();
    const double theta = std::acos(s.centre_in_world.z() / dist),
                 alpha = std::asin(s.radius_mm / dist);
    const double r_exact = 500 * (std::tan(theta + alpha) + std::tan(theta - alpha)) / 2;
    const Eigen::Vector2d dir =
        Eigen::Vector2d(s.centre_in_world.x(), s.centre_in_world.y()).normalized();
    const Eigen::Vector2d exact = x_mm == 0
                                      ? Eigen::Vector2d(320, 240)
                                      : Eigen::Vector2d(Eigen::Vector2d(320, 240) + r_exact * dir);
    EXPECT_NEAR(truth[0].u, exact.x(), 0.01) << x_mm;
    EXPECT_NEAR(truth[0].v, exact.y(), 0.01) << x_mm;
    // Its semi-axes: radial f sin(a) cos(a) / (cos^2 t - sin^2 a),
    // tangential f sin(a) / sqrt(cos^2 t - sin^2 a).
    const double k = std::cos(theta) * std::cos(theta) - std::sin(alpha) * std::sin(alpha);
    const double area = CV_PI * (500 * std::sin(alpha) * std::cos(alpha) / k) *
                        (500 * std::sin(alpha) / std::sqrt(k));
    EXPECT_NEAR(truth[0].area_px / area, 1.0, 0.002) << x_mm;
    EXPECT_NEAR(
        (truth[0].centre_projection - Eigen::Vector2d(320 + 500 * std::tan(theta) * dir.x(),
                                                      240 + 500 * std::tan(theta) * dir.y()))
            .norm(),
        0.0, 1e-9);
    if (x_mm > 0) {
      EXPECT_GT((Eigen::Vector2d(truth[0].u, truth[0].v) - truth[0].centre_projection).norm(),
                0.02);
    }
  }
}

TEST(SceneRenderer, DistortedSilhouetteFollowsTheCameraModel) {
  // With distortion, ground truth stays within a fraction of a pixel of the
  // projected centre (the perspective bias only), and the rendered pixels
  // at the truth are the marker's colour.
  auto calibration = core::LoadCalibration(TestData("calibration.json"));
  ASSERT_TRUE(calibration.ok()) << calibration.error().message;
  const core::Camera& camera = *calibration->Find("left");
  SceneOptions options;
  options.noise_sigma = 0;
  const SceneRenderer renderer(camera, options);
  const ProbePath path(camera, PathKind::kFigure8, 400, 2, core::ThesisProbe());
  for (int i = 0; i < 10; ++i) {
    const auto pose = path.WorldFromTool(i * 0.8);
    std::vector<MarkerTruth> truth;
    const cv::Mat img = renderer.Render(SceneRenderer::ToolSpheres(core::ThesisProbe(), pose), 1.0,
                                        0, 0, &truth, &pose);
    ASSERT_EQ(truth.size(), 4u);
    for (const auto& t : truth) {
      const auto p = camera.Project(pose * core::ThesisProbe().markers_in_tool.at(t.id));
      ASSERT_TRUE(p.has_value());
      EXPECT_NEAR((t.centre_projection - *p).norm(), 0.0, 1e-9);
      EXPECT_LT((Eigen::Vector2d(t.u, t.v) - *p).norm(), 0.6) << "marker " << t.id;
      EXPECT_GT(t.radius_px, 7.0);
      if (t.visible_fraction > 0.99) {
        const cv::Vec3b px = img.at<cv::Vec3b>(cvRound(t.v), cvRound(t.u));
        const cv::Vec3b c = MarkerColour(t.id);
        const int dominant = c[0] > c[1] && c[0] > c[2] ? 0 : (c[1] > c[2] ? 1 : 2);
        EXPECT_GT(px[dominant], 60) << "marker " << t.id;
      }
    }
  }
}

}  // namespace
}  // namespace station::agent

namespace station::agent {
namespace {

// The set-up scenes show what a technician holds up: the wand's two ends at
// its length, the probe pivoting about a fixed tip.
TEST(SimScenes, WandEndsKeepTheirDistanceAndPivotKeepsTheTip) {
  const core::ToolDefinition tool = core::ThesisProbe();
  const core::Camera camera = DefaultSimCamera();
  const ProbePath motion(camera, PathKind::kRandom, 600.0, 3, tool);
  const core::RigidTransform rest =
      ProbePath(camera, PathKind::kStatic, 600.0, 3, tool).WorldFromTool(0);
  const Eigen::Matrix3d axes = camera.camera_from_world().rotation.transpose();
  SetupScene wand(SimScene::kWand, {}, tool, rest, motion, axes);
  SetupScene pivot(SimScene::kPivot, {}, tool, rest, motion, axes);
  const Eigen::Vector3d tip = rest * tool.tip_in_tool;
  for (double t = 0; t < 20; t += 0.7) {
    core::RigidTransform pose;
    const auto ends = wand.Spheres(t, &pose);
    ASSERT_EQ(ends.size(), 2u);
    EXPECT_NEAR((ends[0].centre_in_world - ends[1].centre_in_world).norm(), 250.0, 1e-9);
    pivot.Spheres(t, &pose);
    EXPECT_LT((pose * tool.tip_in_tool - tip).norm(), 1e-9) << "t = " << t;
  }
  EXPECT_FALSE(ParseSimSpec("sim:scene=bowl").ok());
  auto spec = ParseSimSpec("sim:scene=frame");
  ASSERT_TRUE(spec.ok());
  auto source = SyntheticFrameSource::Create(*spec, SourceOptions{});
  ASSERT_FALSE(source.ok());
  EXPECT_NE(source.error().message.find("frame=PATH"), std::string::npos);
}

// wand_centre=markers: the wand's centre follows the path's markers'
// centroid (a close rig's middle of the views), not the tool origin (the
// probe's tip, ~150 mm off); the ends keep their length.
TEST(SimScenes, WandCentredOnTheMarkers) {
  const core::ToolDefinition tool = core::ThesisProbe();
  const core::Camera camera = DefaultSimCamera();
  const ProbePath motion(camera, PathKind::kRandom, 600.0, 3, tool);
  const core::RigidTransform rest =
      ProbePath(camera, PathKind::kStatic, 600.0, 3, tool).WorldFromTool(0);
  SetupSceneOptions options;
  options.wand_on_markers = true;
  SetupScene wand(SimScene::kWand, options, tool, rest, motion,
                  camera.camera_from_world().rotation.transpose());
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  for (const auto& [id, p] : tool.markers_in_tool) centroid += p;
  centroid /= static_cast<double>(tool.markers_in_tool.size());
  for (double t = 0; t < 20; t += 0.7) {
    core::RigidTransform pose;
    const auto ends = wand.Spheres(t, &pose);
    ASSERT_EQ(ends.size(), 2u);
    const Eigen::Vector3d middle = 0.5 * (ends[0].centre_in_world + ends[1].centre_in_world);
    EXPECT_LT((middle - motion.WorldFromTool(t) * centroid).norm(), 1e-9) << "t = " << t;
    EXPECT_NEAR((ends[0].centre_in_world - ends[1].centre_in_world).norm(), 250.0, 1e-9);
  }
  auto spec = ParseSimSpec("sim:scene=wand,wand_centre=markers");
  ASSERT_TRUE(spec.ok()) << spec.error().message;
  EXPECT_TRUE(spec->wand_on_markers);
  auto bad = ParseSimSpec("sim:wand_centre=tip");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.error().message.find("expected tool or markers, got 'tip'"), std::string::npos);
}

// Centroid noise moves each marker's image by the SD asked for, afresh per
// frame, while the truth keeps the projection of the unmoved centre.
TEST(SceneRenderer, CentroidNoiseMovesEachMarkersImage) {
  SceneOptions options;
  options.noise_sigma = 0;
  options.centroid_noise_px = 0.5;
  const SceneRenderer renderer(DefaultSimCamera(), options);
  const core::ToolDefinition tool = core::ThesisProbe();
  const core::RigidTransform pose =
      ProbePath(renderer.camera(), PathKind::kStatic, 600.0, 3, tool).WorldFromTool(0);
  std::vector<double> du, dv;
  for (int frame = 0; frame < 60; ++frame) {
    std::vector<MarkerTruth> truth;
    renderer.Render(SceneRenderer::ToolSpheres(tool, pose), 1.0, (frame * 37 + 11) % 61,
                    (frame * 53 + 5) % 59, &truth);
    ASSERT_EQ(truth.size(), 4u);
    for (const auto& t : truth) {
      const auto p = renderer.camera().Project(pose * tool.markers_in_tool.at(t.id));
      ASSERT_TRUE(p.has_value());
      EXPECT_NEAR((t.centre_projection - *p).norm(), 0.0, 1e-9);
      du.push_back(t.u - p->x());
      dv.push_back(t.v - p->y());
    }
  }
  // 240 draws per axis: the SD estimate is within ~10% (3 sigma).
  for (const auto* d : {&du, &dv}) {
    double mean = 0, ss = 0;
    for (double x : *d) mean += x / static_cast<double>(d->size());
    for (double x : *d) ss += (x - mean) * (x - mean);
    EXPECT_NEAR(std::sqrt(ss / static_cast<double>(d->size() - 1)), 0.5, 0.06);
  }
}

// The probe scenes render the tool rigidly: every sphere at its pose's
// marker, the pose a rotation (a scaled "rotation" would shrink the tool
// while its reported pose stays the same).
TEST(SimScenes, ProbeScenesRenderTheToolRigidlyAtItsPose) {
  const core::ToolDefinition tool = core::ThesisProbe();
  const core::Camera camera = DefaultSimCamera();
  const ProbePath motion(camera, PathKind::kRandom, 600.0, 3, tool);
  const core::RigidTransform rest =
      ProbePath(camera, PathKind::kStatic, 600.0, 3, tool).WorldFromTool(0);
  const Eigen::Matrix3d axes = camera.camera_from_world().rotation.transpose();
  for (SimScene kind : {SimScene::kProbe, SimScene::kPivot, SimScene::kTouch}) {
    SetupScene scene(kind, {}, tool, rest, motion, axes);
    for (double t = 0; t < 20; t += 0.7) {
      core::RigidTransform pose;
      const auto spheres = scene.Spheres(t, &pose);
      ASSERT_EQ(spheres.size(), tool.markers_in_tool.size());
      EXPECT_LT((pose.rotation.transpose() * pose.rotation - Eigen::Matrix3d::Identity()).norm(),
                1e-12)
          << "scene " << static_cast<int>(kind) << ", t = " << t;
      for (const Sphere& s : spheres) {
        EXPECT_LT((s.centre_in_world - pose * tool.markers_in_tool.at(s.id)).norm(), 1e-9);
      }
    }
  }
}

}  // namespace
}  // namespace station::agent

namespace station::agent {
namespace {

// A noise-free render (one exact hue per sphere) gives finite qualities: the
// hue spread's resultant length rounded a hair above 1, whose log made a NaN
// that went out as "quality":null, which the server refuses.
TEST(SyntheticFrameSource, NoiseFreeMarkersHaveAFiniteQuality) {
  auto spec = ParseSimSpec(
      "sim:camera=left,width=640,height=480,distance=400,path=static,noise=0,clutter=0,"
      "decoys=0,light=0,frames=1");
  ASSERT_TRUE(spec.ok()) << spec.error().message;
  auto source = SyntheticFrameSource::Create(*spec, SourceOptions{});
  ASSERT_TRUE(source.ok()) << source.error().message;
  auto frame = (*source)->Next();
  ASSERT_TRUE(frame.ok() && frame->has_value());
  const Segmentation seg = SegmentFrame((*frame)->bgr, ColorLut(DefaultMarkerConfig()));
  ASSERT_EQ(seg.markers.size(), 4u);
  for (const auto& m : seg.markers) {
    ASSERT_TRUE(m.quality.has_value()) << m.id;
    EXPECT_TRUE(std::isfinite(*m.quality)) << m.id;
    EXPECT_GE(*m.quality, 0.0) << m.id;
    EXPECT_LE(*m.quality, 1.0) << m.id;
  }
}

// sim:tools=2 shows the demo scope beside the probe with the same four
// colour classes: an agent reporting up to 2 blobs per id sees both (spec
// section 6); tools is 1 or 2.
TEST(SyntheticFrameSource, TwoToolsShareTheColourClasses) {
  EXPECT_FALSE(ParseSimSpec("sim:tools=3").ok());
  auto spec = ParseSimSpec(
      "sim:camera=left,width=640,height=480,distance=700,path=static,noise=0,clutter=0,"
      "decoys=0,light=0,frames=1,tools=2");
  ASSERT_TRUE(spec.ok()) << spec.error().message;
  EXPECT_EQ(spec->tools, 2);
  auto source = SyntheticFrameSource::Create(*spec, SourceOptions{});
  ASSERT_TRUE(source.ok()) << source.error().message;
  auto frame = (*source)->Next();
  ASSERT_TRUE(frame.ok() && frame->has_value());
  MarkerConfig config = DefaultMarkerConfig();
  config.max_per_id = 2;
  const Segmentation seg = SegmentFrame((*frame)->bgr, ColorLut(config));
  std::map<int, int> per_id;
  for (const auto& m : seg.markers) ++per_id[m.id];
  EXPECT_EQ(per_id, (std::map<int, int>{{1, 2}, {2, 2}, {3, 2}, {4, 2}}));
}

}  // namespace
}  // namespace station::agent
