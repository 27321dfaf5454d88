// The `sim:` frame source: the rendered probe moving along a path (or a
// set-up scene: wand, frame, pivot, touch), with optional ground truth.
#pragma once

#include <memory>
#include <optional>
#include <string>

#include "core/result.h"
#include "pi-agent/frame_source.h"
#include "pi-agent/jsonl_writer.h"
#include "pi-agent/sim_scenes.h"
#include "pi-agent/synthetic_scene.h"

namespace station::agent {

// `sim:key=value,key=value,...`; every key is optional.
struct SimSpec {
  std::string calibration;  // calibration.json; empty = DefaultSimCamera()
  std::string camera;       // camera of the calibration; empty = SourceOptions::camera
  PathKind path = PathKind::kFigure8;
  uint64_t seed = 1;
  double fps = 30;
  int64_t frames = 0;              // 0 = endless
  double noise = 2.0;              // noise sigma, 8-bit levels
  double centroid_noise_px = 0.0;  // SD per axis of each marker image's shift per frame
  double distance_mm = 0;          // 0 = 600 mm, or the calibration's working distance guess
  int width = 1280, height = 720;  // of the default camera only
  int clutter = 24;
  int decoys = 4;
  int clutter_rects = 0;              // large dark marker-coloured rectangles (SceneOptions)
  std::string photo;                  // background photograph; empty = the dark gradient
  cv::Mat photo_bgr;                  // read by Create(); not a key
  double light = 0.2;                 // lighting change amplitude (gain 1 +- light, 7 s period)
  std::string gt;                     // ground-truth JSONL path; empty = none
  SimScene scene = SimScene::kProbe;  // what the camera shows (set-up scenes)
  double wand_mm = 250.0;             // scene=wand: the wand's length
  bool wand_on_markers = false;       // scene=wand: wand_centre=markers (SetupSceneOptions)
  std::string frame;                  // scene=frame: frame.json (world mm) to show
  int frame_id = 1;                   // scene=frame: the markers' colour class
  // 2: the probe scene also shows core::DemoScope() (the probe's colour
  // classes on another geometry) on its own path beside the probe's,
  // crossing it now and then: two tools sharing colours (spec section 6).
  int tools = 1;
  // Set by Create() from a calibration with >= 2 cameras (RigStage); not a key.
  std::optional<core::RigidTransform> stage;
  // The rig's first camera: scales the motion identically for every agent.
  std::optional<core::Camera> stage_camera;
};

// Errors name the key ("sim: noise: expected a number >= 0, got 'x'").
core::Result<SimSpec> ParseSimSpec(const std::string& spec);

class SyntheticFrameSource : public FrameSource {
 public:
  static core::Result<std::unique_ptr<SyntheticFrameSource>> Create(const SimSpec& spec,
                                                                    const SourceOptions& options);
  ~SyntheticFrameSource() override;

  core::Result<std::optional<Frame>> Next() override;
  int width() const override { return renderer_.camera().width(); }
  int height() const override { return renderer_.camera().height(); }
  double fps() const override { return spec_.fps; }
  std::string Describe() const override;
  const SceneRenderer& renderer() const { return renderer_; }

 private:
  SyntheticFrameSource(SimSpec spec, const SourceOptions& options, core::Camera camera,
                       core::PointSet frame);

  SimSpec spec_;
  SourceOptions options_;
  SceneRenderer renderer_;
  ProbePath path_;
  core::ToolDefinition tool_;
  SetupScene scene_;
  std::optional<ProbePath> second_path_;  // tools=2: the scope's path
  std::unique_ptr<JsonlWriter> gt_;
  int64_t next_index_ = 0;
  int64_t last_slot_ = -1;  // paced: the previous exposure's slot on the frame grid
};

}  // namespace station::agent
