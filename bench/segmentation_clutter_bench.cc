// Segmentation in a room, 1920x1080, one thread: the probe's four spheres
// (a) on the dark background, (b) the same frames with a dozen large dark
// rectangles of marker colours (V 50-70, saturated: every pixel passes the
// colour test), (c) over photographs from Debian's opencv-doc with the
// spheres composited in, and (d) the photographs alone, for the false-marker
// rate. The thesis' four-pass method (Appendix B) runs on the same frames.
//   segmentation_clutter_bench [--frames N] [--photos DIR] [--repeats N]
//                              [--scene NAME] [--no-thesis] [--min-quality Q] [--hot]
#include <CLI/CLI.hpp>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <functional>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "bench/thesis_segmentation.h"
#include "pi-agent/segmenter.h"
#include "pi-agent/synthetic_scene.h"

namespace {

using namespace station;
using agent::MarkerTruth;

struct Scene {
  std::string name;
  std::vector<cv::Mat> frames;
  std::vector<std::vector<MarkerTruth>> truth;
};

// The thesis rig's 1080p camera (60 degree horizontal field), as
// segmentation_bench.
core::Camera BenchCamera() {
  core::Intrinsics in;
  in.width = 1920;
  in.height = 1080;
  in.K << 1663, 0, 959.5, 0, 1663, 539.5, 0, 0, 1;
  in.distortion = {-0.1, 0.03, 0, 0, 0};
  return core::Camera::FromModel("left", in, core::RigidTransform::Identity());
}

// `n` frames of the probe along a random path (600 mm) over `options`' scene;
// without the probe when `with_probe` is false.
void AddFrames(const agent::SceneOptions& options, int n, int first, bool with_probe,
               Scene& scene) {
  const agent::SceneRenderer renderer(BenchCamera(), options);
  const agent::ProbePath path(renderer.camera(), agent::PathKind::kRandom, 600, 5,
                              core::ThesisProbe());
  for (int i = first; i < first + n; ++i) {
    const auto pose = path.WorldFromTool(i * 0.45);
    std::vector<MarkerTruth> truth;
    const auto spheres = with_probe ? agent::SceneRenderer::ToolSpheres(core::ThesisProbe(), pose)
                                    : std::vector<agent::Sphere>{};
    scene.frames.push_back(
        renderer.Render(spheres, 0.9 + 0.1 * std::sin(i), i * 7, i * 3, &truth, &pose));
    scene.truth.push_back(truth);
  }
}

// This thread's CPU time in ms: on a shared machine the wall clock also
// counts the time other processes held the core.
double ThreadCpuMs() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) * 1e3 + static_cast<double>(t.tv_nsec) * 1e-6;
}

struct Score {
  double ms = 0, p99_ms = 0;
  int found = 0, expected = 0, false_markers = 0;
  double rms_px = 0, max_px = 0;
};

using Method = std::function<std::vector<bench::Centroid>(const cv::Mat&)>;

// Per method, scene and frame, the fastest of the method's tries in thread
// CPU time (a shared machine only ever adds time). The tries go round
// every scene's frames and every method in turn, not one frame's tries
// back to back: a shared host's slow spells (seconds long here) then fall
// on all of them alike, so the ratios between scenes and methods hold, and
// each try meets its frame out of the cache, as a camera's new frame is.
// `hot`: each frame's tries back to back instead (its sampled rows stay in
// the cache between tries).
std::vector<std::vector<std::vector<double>>> BestTimes(const std::vector<const Scene*>& scenes,
                                                        const std::vector<Method>& methods,
                                                        const std::vector<int>& tries, bool hot) {
  std::vector<std::vector<std::vector<double>>> best(methods.size());
  for (auto& per_method : best) {
    for (const Scene* scene : scenes) per_method.emplace_back(scene->frames.size(), 1e300);
  }
  const auto time = [&](size_t m, size_t s, size_t i) {
    const double t0 = ThreadCpuMs();
    const auto c = methods[m](scenes[s]->frames[i]);
    best[m][s][i] = std::min(best[m][s][i], ThreadCpuMs() - t0);
    if (c.size() > 1000) std::printf("?");  // keeps the call
  };
  const int most = *std::max_element(tries.begin(), tries.end());
  for (int k = 0; k < (hot ? 1 : most); ++k) {
    for (size_t s = 0; s < scenes.size(); ++s) {
      for (size_t i = 0; i < scenes[s]->frames.size(); ++i) {
        for (size_t m = 0; m < methods.size(); ++m) {
          if (hot) {
            for (int t = 0; t < tries[m]; ++t) time(m, s, i);
          } else if (k < tries[m]) {
            time(m, s, i);
          }
        }
      }
    }
  }
  return best;
}

// The mean and the 99th percentile of a scene's per-frame times.
void SetTimes(std::vector<double> per_frame, Score& s) {
  double sum = 0;
  for (double t : per_frame) sum += t;
  s.ms = sum / static_cast<double>(per_frame.size());
  std::sort(per_frame.begin(), per_frame.end());
  // Nearest rank: the smallest time that at least 99% of the frames do not
  // exceed (with 12 frames, the slowest).
  const double rank = std::ceil(0.99 * static_cast<double>(per_frame.size()));
  s.p99_ms = per_frame[static_cast<size_t>(std::max(rank, 1.0)) - 1];
}

// Found: a reported marker of the right id within 2 px of a fully visible
// sphere's silhouette centroid. False: a reported marker within 2 px of no
// sphere of its id. Accuracy only; BestTimes times.
template <typename F>
Score Evaluate(const Scene& scene, F&& method) {
  Score s;
  double sum_sq = 0;
  for (size_t i = 0; i < scene.frames.size(); ++i) {
    const auto found = method(scene.frames[i]);
    for (const auto& c : found) {
      bool near_truth = false;
      for (const auto& t : scene.truth[i])
        near_truth |= t.id == c.id && std::hypot(c.u - t.u, c.v - t.v) < 2.0;
      s.false_markers += near_truth ? 0 : 1;
    }
    for (const auto& t : scene.truth[i]) {
      if (!t.in_image || t.visible_fraction < 0.999) continue;
      ++s.expected;
      for (const auto& c : found) {
        const double e = std::hypot(c.u - t.u, c.v - t.v);
        if (c.id != t.id || e >= 2.0) continue;
        sum_sq += e * e;
        s.max_px = std::max(s.max_px, e);
        ++s.found;
        break;
      }
    }
  }
  s.rms_px = s.found > 0 ? std::sqrt(sum_sq / s.found) : 0;
  return s;
}

std::vector<bench::Centroid> OnePass(const cv::Mat& image, const agent::ColorLut& lut,
                                     const agent::SegmentOptions& options) {
  std::vector<bench::Centroid> out;
  for (const auto& m : agent::SegmentFrame(image, lut, options).markers) {
    out.push_back({m.id, m.u, m.v});
  }
  return out;
}

// Ordinary photographs of opencv-doc: fruit, faces, rooms, a street, a
// painting, fur, a butterfly (scaled up to 1080p and centre-cropped).
const char* const kPhotos[] = {"fruits.jpg", "baboon.jpg",       "building.jpg",
                               "home.jpg",   "messi5.jpg",       "butterfly.jpg",
                               "stuff.jpg",  "squirrel_cls.jpg", "starry_night.jpg",
                               "aero1.jpg",  "leuvenA.jpg",      "rubberwhale1.png"};

}  // namespace

// Whether scene `name` runs for --scene `only` (an exact name picks that
// scene alone: "dark" is also part of "dark+12 rects").
bool Selected(const std::string& name, const std::string& only) {
  const bool exact =
      only == "dark" || only == "dark+12 rects" || only == "photos+probe" || only == "photos only";
  return exact ? name == only : name.find(only) != std::string::npos;
}

// The four scenes: dark, dark with a dozen rectangles, photographs with the
// probe, photographs alone (the last two only where opencv-doc is installed).
// Only the selected scenes are rendered: rendering the photographs costs
// more than segmenting them, which hid the segmenter in profiles.
std::vector<Scene> BuildScenes(int frames, const std::string& photos, const std::string& only) {
  std::vector<Scene> scenes(4);
  scenes[0].name = "dark";
  scenes[1].name = "dark+12 rects";
  scenes[2].name = "photos+probe";
  scenes[3].name = "photos only";
  agent::SceneOptions options;
  options.seed = 3;
  if (Selected(scenes[0].name, only)) AddFrames(options, frames, 0, true, scenes[0]);
  options.clutter_rects = 12;
  if (Selected(scenes[1].name, only)) AddFrames(options, frames, 0, true, scenes[1]);
  const bool with_photos = Selected(scenes[2].name, only) || Selected(scenes[3].name, only);
  int n_photos = 0;
  for (const char* name : kPhotos) {
    if (!with_photos) break;
    const cv::Mat photo = cv::imread((std::filesystem::path(photos) / name).string());
    if (photo.empty()) continue;
    agent::SceneOptions p;
    p.photo = photo;
    p.clutter = 0;
    p.seed = 11 + static_cast<uint64_t>(n_photos);
    AddFrames(p, 2, 2 * n_photos, true, scenes[2]);
    AddFrames(p, 4, 4 * n_photos, false, scenes[3]);
    ++n_photos;
  }
  if (n_photos == 0 && with_photos) {
    std::fprintf(stderr, "no photographs under %s (apt install opencv-doc); synthetic only\n",
                 photos.c_str());
    scenes.resize(2);
  }
  return scenes;
}

int main(int argc, char** argv) {
  CLI::App app{"segmentation in cluttered 1080p scenes: ours against the thesis' four-pass"};
  int frames = 12, repeats = 5;
  std::string photos = "/usr/share/doc/opencv-doc/examples/data", only;
  bool no_thesis = false, hot = false;
  double min_quality = -1;  // < 0: the agent's default
  agent::SegmentOptions segment_options;
  app.add_option("--frames", frames, "frames per synthetic scene")->check(CLI::Range(1, 1000));
  app.add_option("--repeats", repeats, "timed tries per frame (the fastest counts)")
      ->check(CLI::Range(1, 100));
  app.add_option("--photos", photos, "folder of opencv-doc's sample images");
  app.add_option(
      "--scene", only,
      "only the scene of this name, else those whose name contains it (dark, rects, photos)");
  app.add_flag("--no-thesis", no_thesis, "skip the thesis' method (for profiling ours)");
  app.add_flag("--hot", hot,
               "time each frame's tries back to back (its rows stay in the cache), not in turn "
               "with every other frame's");
  app.add_option("--min-quality", min_quality,
                 "every marker's min_quality (default: the agent's, MarkerSpec::min_quality)")
      ->check(CLI::Range(0.0, 1.0));
  app.add_option("--coarse-step", segment_options.coarse_step, "the segmenter's first-pass step")
      ->check(CLI::Range(1, 8));
  CLI11_PARSE(app, argc, argv);
  cv::setNumThreads(1);

  agent::MarkerConfig config = agent::DefaultMarkerConfig();
  // Unless --min-quality is given, the agent's defaults apply.
  if (min_quality >= 0) {
    for (auto& m : config.markers) m.min_quality = min_quality;
  }
  const agent::ColorLut lut(config);
  const std::vector<Scene> scenes = BuildScenes(frames, photos, only);
  const int n_photos = scenes.size() > 2 ? static_cast<int>(scenes[3].frames.size()) / 4 : 0;
  std::printf(
      "segmentation_clutter_bench: 1920x1080, one thread, per frame the best of %d tries (thread "
      "CPU time, %s); %d photographs\n",
      repeats, hot ? "back to back: --hot" : "in turn with every other frame's", n_photos);
  // "vs thesis": the thesis' time over this method's on the same frames;
  // "vs dark": this method's time over its own on the dark scene.
  std::printf("%-14s %-7s %6s %9s %8s %9s %7s %8s %8s %7s %6s\n", "scene", "method", "frames",
              "ms/frame", "p99 ms", "vs thesis", "vs dark", "found", "rms px", "max px", "false");
  std::vector<const Scene*> selected;
  for (const Scene& scene : scenes) {
    if (Selected(scene.name, only)) selected.push_back(&scene);
  }
  const Method ours_method = [&](const cv::Mat& f) { return OnePass(f, lut, segment_options); };
  const Method thesis_method = [&](const cv::Mat& f) { return bench::ThesisFourPass(f, config); };
  std::vector<Method> methods{ours_method};
  std::vector<int> tries{repeats};
  if (!no_thesis) {
    methods.push_back(thesis_method);
    tries.push_back(std::max(1, repeats / 2));
  }
  const auto times = BestTimes(selected, methods, tries, hot);
  double ours_dark = 0;
  for (size_t k = 0; k < selected.size(); ++k) {
    const Scene& scene = *selected[k];
    Score thesis;
    if (!no_thesis) {
      thesis = Evaluate(scene, thesis_method);
      SetTimes(times[1][k], thesis);
    }
    Score ours = Evaluate(scene, ours_method);
    SetTimes(times[0][k], ours);
    if (scene.name == "dark") ours_dark = ours.ms;
    const auto row = [&](const char* method, const Score& s, double speedup, double vs_dark) {
      std::printf("%-14s %-7s %6zu %9.3f %8.3f %8.1fx %6.2fx %4d/%-3d %8.3f %7.3f %6d\n",
                  scene.name.c_str(), method, scene.frames.size(), s.ms, s.p99_ms, speedup, vs_dark,
                  s.found, s.expected, s.rms_px, s.max_px, s.false_markers);
    };
    if (!no_thesis) row("thesis", thesis, 1.0, 0.0);
    row("ours", ours, no_thesis ? 0.0 : thesis.ms / ours.ms,
        ours_dark > 0 ? ours.ms / ours_dark : 0.0);
  }
  return 0;
}
