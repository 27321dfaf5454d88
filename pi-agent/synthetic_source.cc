// `sim:` spec parsing and the synthetic frame source.
#include "pi-agent/synthetic_source.h"

#include <spdlog/spdlog.h>

#include <charconv>
#include <cmath>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <thread>

#include "core/io/clock.h"
#include "core/io/file_io.h"

namespace station::agent {
namespace {

core::Result<double> ParseNumber(const std::string& key, const std::string& value, double min,
                                 double max) {
  double out = 0;
  const auto [end, ec] = std::from_chars(value.data(), value.data() + value.size(), out);
  if (ec != std::errc() || end != value.data() + value.size() || !(out >= min && out <= max)) {
    return core::Fail("sim: " + key + ": expected a number in [" + std::to_string(min) + ", " +
                      std::to_string(max) + "], got '" + value + "'");
  }
  return out;
}

core::Result<int64_t> ParseInt(const std::string& key, const std::string& value, int64_t min,
                               int64_t max) {
  int64_t out = 0;
  const auto [end, ec] = std::from_chars(value.data(), value.data() + value.size(), out);
  if (ec != std::errc() || end != value.data() + value.size() || out < min || out > max) {
    return core::Fail("sim: " + key + ": expected an integer in [" + std::to_string(min) + ", " +
                      std::to_string(max) + "], got '" + value + "'");
  }
  return out;
}

// Parses `value` as an integer in [min, max] into *field.
template <typename T>
core::Status SetInt(const std::string& key, const std::string& value, int64_t min, int64_t max,
                    T* field) {
  auto v = ParseInt(key, value, min, max);
  if (!v.ok()) return v.error();
  *field = static_cast<T>(*v);
  return core::OkStatus();
}

// Parses `value` as a number in [min, max] into *field.
core::Status SetNumber(const std::string& key, const std::string& value, double min, double max,
                       double* field) {
  auto v = ParseNumber(key, value, min, max);
  if (!v.ok()) return v.error();
  *field = *v;
  return core::OkStatus();
}

core::Status SetPath(const std::string& value, SimSpec& spec) {
  if (value == "figure8") {
    spec.path = PathKind::kFigure8;
  } else if (value == "random") {
    spec.path = PathKind::kRandom;
  } else if (value == "static") {
    spec.path = PathKind::kStatic;
  } else {
    return core::Fail("sim: path: expected figure8, random or static, got '" + value + "'");
  }
  return core::OkStatus();
}

// Sets the field of one `key=value` item of a sim: spec.
core::Status SetSimKey(const std::string& key, const std::string& value, SimSpec& spec) {
  if (key == "calibration") {
    spec.calibration = value;
  } else if (key == "camera") {
    spec.camera = value;
  } else if (key == "gt") {
    spec.gt = value;
  } else if (key == "path") {
    return SetPath(value, spec);
  } else if (key == "seed") {
    return SetInt(key, value, 0, INT64_MAX, &spec.seed);
  } else if (key == "frames") {
    return SetInt(key, value, 0, INT64_MAX, &spec.frames);
  } else if (key == "width" || key == "height") {
    return SetInt(key, value, 64, 8192, key == "width" ? &spec.width : &spec.height);
  } else if (key == "clutter" || key == "decoys") {
    return SetInt(key, value, 0, 1000, key == "clutter" ? &spec.clutter : &spec.decoys);
  } else if (key == "clutter_rects") {
    return SetInt(key, value, 0, 1000, &spec.clutter_rects);
  } else if (key == "photo") {
    spec.photo = value;
  } else if (key == "fps") {
    return SetNumber(key, value, 0.1, 1000, &spec.fps);
  } else if (key == "noise") {
    return SetNumber(key, value, 0, 64, &spec.noise);
  } else if (key == "centroid_noise") {
    return SetNumber(key, value, 0, 10, &spec.centroid_noise_px);
  } else if (key == "distance") {
    return SetNumber(key, value, 50, 10000, &spec.distance_mm);
  } else if (key == "light") {
    return SetNumber(key, value, 0, 0.9, &spec.light);
  } else if (key == "scene") {
    auto scene = ParseSimScene(value);
    if (!scene.ok()) return scene.error();
    spec.scene = *scene;
  } else if (key == "wand") {
    return SetNumber(key, value, 50, 2000, &spec.wand_mm);
  } else if (key == "wand_centre") {
    if (value != "tool" && value != "markers")
      return core::Fail("sim: wand_centre: expected tool or markers, got '" + value + "'");
    spec.wand_on_markers = value == "markers";
  } else if (key == "frame") {
    spec.frame = value;
  } else if (key == "frame_id") {
    return SetInt(key, value, 1, 255, &spec.frame_id);
  } else if (key == "tools") {
    return SetInt(key, value, 1, 2, &spec.tools);
  } else {
    return core::Fail(
        "sim: unknown key '" + key +
        "' (known: calibration, camera, path, seed, fps, frames, noise, centroid_noise, distance, "
        "width, height, clutter, decoys, clutter_rects, photo, light, gt, scene, wand, "
        "wand_centre, frame, frame_id, tools)");
  }
  return core::OkStatus();
}

nlohmann::json TruthLine(int64_t index, int64_t capture_us, const std::string& camera,
                         const core::RigidTransform& world_from_tool,
                         const std::vector<MarkerTruth>& truth) {
  nlohmann::json markers = nlohmann::json::array();
  for (const auto& t : truth) {
    markers.push_back({{"id", t.id},
                       {"u", t.u},
                       {"v", t.v},
                       {"area", t.area_px},
                       {"radius_px", t.radius_px},
                       {"visible_fraction", t.visible_fraction},
                       {"in_image", t.in_image},
                       {"centre_projection", {t.centre_projection.x(), t.centre_projection.y()}}});
  }
  const Eigen::Quaterniond q = world_from_tool.Quaternion();
  const Eigen::Vector3d& p = world_from_tool.translation;
  return {{"seq", index},
          {"capture_us", capture_us},
          {"camera", camera},
          {"world_from_tool",
           {{"rotation", {q.w(), q.x(), q.y(), q.z()}}, {"t", {p.x(), p.y(), p.z()}}}},
          {"markers", markers}};
}

}  // namespace

core::Result<SimSpec> ParseSimSpec(const std::string& text) {
  if (text.rfind("sim:", 0) != 0) return core::Fail("sim: a synthetic source starts with 'sim:'");
  SimSpec spec;
  std::string rest = text.substr(4);
  size_t pos = 0;
  while (pos < rest.size()) {
    size_t comma = rest.find(',', pos);
    if (comma == std::string::npos) comma = rest.size();
    const std::string item = rest.substr(pos, comma - pos);
    pos = comma + 1;
    if (item.empty()) continue;
    const size_t eq = item.find('=');
    if (eq == std::string::npos || eq == 0)
      return core::Fail("sim: expected key=value, got '" + item + "'");
    STATION_RETURN_IF_ERROR(SetSimKey(item.substr(0, eq), item.substr(eq + 1), spec));
  }
  return spec;
}

core::Result<std::unique_ptr<SyntheticFrameSource>> SyntheticFrameSource::Create(
    const SimSpec& spec, const SourceOptions& options) {
  SimSpec s = spec;
  if (s.camera.empty()) s.camera = options.camera;
  if (!s.photo.empty()) {
    s.photo_bgr = cv::imread(s.photo, cv::IMREAD_COLOR);
    if (s.photo_bgr.empty()) return core::Fail("sim: photo: cannot read image '" + s.photo + "'");
  }
  core::Camera camera = DefaultSimCamera(s.width, s.height);
  if (!s.calibration.empty()) {
    auto calibration = core::LoadCalibration(s.calibration);
    if (!calibration.ok()) return core::Fail("sim: " + calibration.error().message);
    const core::Camera* found = calibration->Find(s.camera);
    if (found == nullptr) {
      return core::Fail("sim: calibration '" + s.calibration + "' has no camera named '" +
                        s.camera + "'");
    }
    if (!found->has_model()) {
      return core::Fail("sim: camera '" + s.camera + "' of '" + s.calibration +
                        "' is DLT only (P); the renderer needs K, dist, R, t");
    }
    camera = *found;
    // With two or more cameras, every agent renders the probe at the same
    // world pose (the rig's common stage), so the server can triangulate.
    double rig_distance = 0;
    auto stage = RigStage(calibration->cameras, &rig_distance);
    if (stage.ok()) {
      s.stage = *stage;
      for (const auto& c : calibration->cameras) {
        if (c.has_model() && !s.stage_camera) s.stage_camera = c;
      }
      if (s.distance_mm == 0) s.distance_mm = rig_distance;
    }
  } else {
    camera = core::Camera::FromModel(s.camera, camera.intrinsics(), camera.camera_from_world());
  }
  if (s.distance_mm == 0) {
    // Default: 600 mm (the thesis rig's camera distance), but no closer than
    // fits the whole probe (about 150 mm) in the shorter image side.
    const double f = camera.intrinsics().K(1, 1);
    s.distance_mm = std::max(600.0, 1.3 * 180.0 * f / camera.height());
  }
  core::PointSet frame;
  if (s.scene == SimScene::kFrame) {
    if (s.frame.empty()) return core::Fail("sim: scene=frame needs frame=PATH (a frame.json)");
    auto loaded = core::LoadPointSet(s.frame);
    if (!loaded.ok()) return core::Fail("sim: frame: " + loaded.error().message);
    frame = std::move(loaded).value();
  }
  auto source = std::unique_ptr<SyntheticFrameSource>(
      new SyntheticFrameSource(s, options, camera, std::move(frame)));
  if (!s.gt.empty()) {
    auto writer = JsonlWriter::Open(s.gt);
    if (!writer.ok()) return core::Fail("sim: gt: " + writer.error().message);
    source->gt_ = std::move(*writer);
  }
  return source;
}

namespace {

// The rotation of the stage the scenes move in: the rig's, else the camera's
// own axes (z away from the camera, as the stage's).
Eigen::Matrix3d StageAxes(const SimSpec& spec, const core::Camera& camera) {
  return spec.stage ? spec.stage->rotation : camera.camera_from_world().rotation.transpose();
}

ProbePath MakePath(const SimSpec& spec, const core::Camera& camera, PathKind kind,
                   const core::ToolDefinition& tool = core::ThesisProbe(),
                   uint64_t seed_offset = 0) {
  const uint64_t seed = spec.seed + seed_offset;
  return spec.stage ? ProbePath(spec.stage_camera ? *spec.stage_camera : camera, *spec.stage, kind,
                                spec.distance_mm, seed, tool)
                    : ProbePath(camera, kind, spec.distance_mm, seed, tool);
}

// tools=2: the scope's path, another seed's, beside the probe's.
std::optional<ProbePath> MakeSecondPath(const SimSpec& spec, const core::Camera& camera) {
  if (spec.tools < 2 || spec.scene != SimScene::kProbe) return std::nullopt;
  return MakePath(spec, camera, spec.path, core::DemoScope(), 1000);
}

// The scope's pose: its path's, 90 mm to the side along the stage's x (the
// paths swing further, so the tools cross) and turned 25 degrees about the
// viewing direction so that its shaft leans away from the probe's.
core::RigidTransform ScopePose(const ProbePath& path, const Eigen::Matrix3d& stage_axes,
                               double t_s) {
  const core::RigidTransform on_path = path.WorldFromTool(t_s);
  const Eigen::Vector3d centre = on_path * Eigen::Vector3d(0, 140, 20);
  const Eigen::Matrix3d turn = Eigen::AngleAxisd(0.44, stage_axes.col(2)).toRotationMatrix();
  core::RigidTransform pose{turn * on_path.rotation, Eigen::Vector3d::Zero()};
  pose.translation =
      centre + stage_axes.col(0) * 90.0 - pose.rotation * Eigen::Vector3d(0, 140, 20);
  return pose;
}

}  // namespace

SyntheticFrameSource::SyntheticFrameSource(SimSpec spec, const SourceOptions& options,
                                           core::Camera camera, core::PointSet frame)
    : spec_(std::move(spec)),
      options_(options),
      renderer_(camera, SceneOptions{spec_.noise, 4, spec_.clutter, spec_.decoys, 0.45, 0.55, true,
                                     spec_.seed, spec_.clutter_rects, spec_.photo_bgr,
                                     spec_.centroid_noise_px}),
      path_(MakePath(spec_, camera, spec_.path)),
      tool_(core::ThesisProbe()),
      scene_(spec_.scene,
             SetupSceneOptions{
                 spec_.wand_mm, {1, 2}, spec_.wand_on_markers, std::move(frame), spec_.frame_id},
             tool_, MakePath(spec_, camera, PathKind::kStatic).WorldFromTool(0), path_,
             StageAxes(spec_, camera)),
      second_path_(MakeSecondPath(spec_, camera)) {}

SyntheticFrameSource::~SyntheticFrameSource() {
  if (gt_) {
    if (auto st = gt_->Commit(); !st.ok()) spdlog::error("{}", st.error().message);
  }
}

core::Result<std::optional<Frame>> SyntheticFrameSource::Next() {
  if (spec_.frames > 0 && next_index_ >= spec_.frames) return std::optional<Frame>();
  const int64_t index = next_index_++;
  double t_s = static_cast<double>(index) / spec_.fps;
  int64_t exposure_us = 0;
  if (options_.paced) {
    // Live, the simulated cameras are genlocked: exposures fall on one grid
    // of the host's monotonic clock and the path is a function of that clock,
    // so agents on one host render the same probe pose at the same instant
    // however far apart they started (a late frame skips to the next slot,
    // as a real camera's would).
    const auto period_us = static_cast<int64_t>(std::llround(1e6 / spec_.fps));
    const int64_t now_us = core::SteadyNowUs();
    const int64_t slot = std::max(last_slot_ + 1, (now_us + period_us - 1) / period_us);
    last_slot_ = slot;
    exposure_us = slot * period_us;
    const int64_t wait = exposure_us - now_us;
    if (wait > 0) std::this_thread::sleep_for(std::chrono::microseconds(wait));
    t_s = static_cast<double>(exposure_us) * 1e-6;
  }
  core::RigidTransform world_from_tool;
  std::vector<Sphere> spheres = scene_.Spheres(t_s, &world_from_tool);
  if (second_path_) {
    const auto scope = SceneRenderer::ToolSpheres(
        core::DemoScope(), ScopePose(*second_path_, StageAxes(spec_, renderer_.camera()), t_s));
    spheres.insert(spheres.end(), scope.begin(), scope.end());
  }
  // Lighting drifts slowly (a 7 s period), as daylight or a flickering lamp.
  const double gain = 1.0 - spec_.light * 0.5 + spec_.light * 0.5 * std::sin(2 * CV_PI * t_s / 7.0);
  std::vector<MarkerTruth> truth;
  Frame frame;
  // Noise window moves pseudo-randomly so that frames' noise is uncorrelated.
  const auto ox = static_cast<int>((index * 37 + 11) % 61),
             oy = static_cast<int>((index * 53 + 5) % 59);
  // The probe's shaft is drawn only in the scenes that show the probe.
  const bool probe = scene_.scene() != SimScene::kWand && scene_.scene() != SimScene::kFrame;
  frame.bgr = renderer_.Render(spheres, gain, ox, oy, &truth, probe ? &world_from_tool : nullptr);
  frame.index = index;
  // The exposure instant, not the end of rendering (which varies per frame).
  frame.capture_us = options_.paced ? exposure_us : core::SteadyNowUs();
  if (gt_) {
    STATION_RETURN_IF_ERROR(gt_->Write(
        TruthLine(index, frame.capture_us, renderer_.camera().name(), world_from_tool, truth)
            .dump()));
  }
  return std::optional<Frame>(std::move(frame));
}

std::string SyntheticFrameSource::Describe() const {
  return "sim: " + std::to_string(width()) + "x" + std::to_string(height()) + " camera '" +
         renderer_.camera().name() + "', " + std::to_string(spec_.distance_mm) + " mm";
}

}  // namespace station::agent
