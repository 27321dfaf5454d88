// Segmentation in cluttered scenes against the renderer's ground truth:
// markers half over darker regions of their own hue, large marker-coloured
// rectangles, photographs (opencv-doc) with and without spheres, several
// markers of one colour, and the quality score.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <random>

#include "pi-agent/segmenter.h"
#include "pi-agent/synthetic_scene.h"

namespace station::agent {
namespace {

core::Camera TestCamera() {
  core::Intrinsics in;
  in.width = 640;
  in.height = 480;
  in.K << 600, 0, 322.5, 0, 600, 237.5, 0, 0, 1;
  in.distortion = {-0.15, 0.06, 0.0008, -0.0005, 0.0};
  return core::Camera::FromModel("left", in, core::RigidTransform::Identity());
}

// Reported markers of `id` within `tol` px of (u, v).
int CountNear(const Segmentation& seg, int id, double u, double v, double tol, double* err) {
  int n = 0;
  for (const auto& m : seg.markers) {
    if (m.id != id || std::hypot(m.u - u, m.v - v) > tol) continue;
    ++n;
    if (err) *err = std::hypot(m.u - u, m.v - v);
  }
  return n;
}

// Median V of the pixels within 0.8 radii of a marker's centre.
double MedianValue(const cv::Mat& img, const MarkerTruth& t) {
  std::vector<int> v;
  const double r = 0.8 * t.radius_px;
  for (int y = cvFloor(t.v - r); y <= cvCeil(t.v + r); ++y) {
    for (int x = cvFloor(t.u - r); x <= cvCeil(t.u + r); ++x) {
      if (std::hypot(x - t.u, y - t.v) > r) continue;
      const auto p = img.at<cv::Vec3b>(y, x);
      v.push_back(std::max({p[0], p[1], p[2]}));
    }
  }
  std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
  return v[v.size() / 2];
}

// The marker's hue at value v, as BGR.
cv::Scalar HueAtValue(int id, double v) {
  const cv::Vec3b c = MarkerColour(id);
  cv::Mat bgr(1, 1, CV_8UC3, cv::Scalar(c[0], c[1], c[2])), hsv;
  cv::cvtColor(bgr, hsv, cv::COLOR_BGR2HSV);
  hsv.at<cv::Vec3b>(0, 0)[2] = cv::saturate_cast<uint8_t>(v);
  cv::cvtColor(hsv, bgr, cv::COLOR_HSV2BGR);
  const cv::Vec3b o = bgr.at<cv::Vec3b>(0, 0);
  return cv::Scalar(o[0], o[1], o[2]);
}

// What HalfOverlapScenes measured against the renderer's truth.
struct HalfOverlapResult {
  int expected = 0, found = 0, off = 0;  // off: reported 1-3 radii from the truth
  double rms = 0, max_err = 0;
};

// 30 frames of the probe, each marker half over a region of its hue (an
// edge through its centre at a random angle, 2 radii out), the region's V
// = the marker's median V / 1.5; spheres shaded with `ambient` (the rest
// diffuse); the segmenter given the camera's lens when `lens_known`.
HalfOverlapResult HalfOverlapScenes(double ambient, bool lens_known = false) {
  const core::Camera camera = TestCamera();
  SceneOptions plain;
  plain.clutter = 0;
  plain.ambient = ambient;
  plain.diffuse = 1.0 - ambient;
  const SceneRenderer first(camera, plain);
  const ProbePath path(camera, PathKind::kRandom, 380.0, 21, core::ThesisProbe());
  const ColorLut lut(DefaultMarkerConfig());
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> angle(0, 2 * CV_PI);
  HalfOverlapResult res;
  double sum_sq = 0;
  for (int frame = 0; frame < 30; ++frame) {
    const auto pose = path.WorldFromTool(frame * 0.53);
    const auto spheres = SceneRenderer::ToolSpheres(core::ThesisProbe(), pose);
    std::vector<MarkerTruth> truth;
    const cv::Mat clean = first.Render(spheres, 1.0, 0, 0, &truth);
    cv::Mat background = first.background().clone();
    for (const auto& t : truth) {
      const double a = angle(rng), r = t.radius_px;
      const cv::Point2f n(static_cast<float>(std::cos(a)), static_cast<float>(std::sin(a)));
      const cv::Point2f c(static_cast<float>(t.u), static_cast<float>(t.v));
      const cv::RotatedRect region(c + n * static_cast<float>(r),
                                   cv::Size2f(static_cast<float>(2 * r), static_cast<float>(4 * r)),
                                   static_cast<float>(a * 180 / CV_PI));
      cv::Point2f v[4];
      region.points(v);
      std::vector<cv::Point> poly(v, v + 4);
      cv::fillConvexPoly(background, poly, HueAtValue(t.id, MedianValue(clean, t) / 1.5),
                         cv::LINE_AA);
    }
    SceneOptions with_regions = plain;
    with_regions.photo = background;
    with_regions.seed = 100 + static_cast<uint64_t>(frame);
    const SceneRenderer renderer(camera, with_regions);
    const cv::Mat img = renderer.Render(spheres, 1.0, frame, 2 * frame, &truth);
    SegmentOptions options;
    if (lens_known) options.lens = camera.intrinsics();
    const Segmentation seg = SegmentFrame(img, lut, options);
    for (const auto& t : truth) {
      if (!t.in_image || t.visible_fraction < 0.999) continue;
      ++res.expected;
      double err = 0;
      res.off += CountNear(seg, t.id, t.u, t.v, 3 * t.radius_px, nullptr) -
                 CountNear(seg, t.id, t.u, t.v, 1.0, nullptr);
      if (CountNear(seg, t.id, t.u, t.v, 1.0, &err) != 1) {
        for (const Blob& b : seg.blobs) {
          if (b.id == t.id && std::hypot(b.bbox.x + b.bbox.width / 2.0 - t.u,
                                         b.bbox.y + b.bbox.height / 2.0 - t.v) < 3 * t.radius_px)
            std::printf("missed: frame %d id %d: %s, split %d, r %.2f, circ %.3f, edge %.3f\n",
                        frame, t.id, ToString(b.verdict), b.split ? 1 : 0, t.radius_px,
                        b.circularity, b.edge_error_px);
        }
        continue;
      }
      ++res.found;
      res.max_err = std::max(res.max_err, err);
      sum_sq += err * err;
    }
  }
  res.rms = std::sqrt(sum_sq / std::max(res.found, 1));
  std::printf(
      "half over own hue, ambient %.2f%s: %d/%d found, rms %.4f max %.4f px, %d reported > 1 px "
      "off\n",
      ambient, lens_known ? ", lens known" : "", res.found, res.expected, res.rms, res.max_err,
      res.off);
  return res;
}

// Issue 14's target is >= 99% found, centroid <= 0.1 px; the second is
// met only with the camera's lens known (the next test). Without it,
// measured 2026-12-18: 120/120 found, rms 0.114 px, max
// 0.318 px (117/120, 0.127 and 0.373 before the outline fit took back the
// arc's far ends; 19/120, ~1 px, before the outline fit). The marker's
// shaded limb passes through the region's brightness, so the edge against
// the region cannot be placed by colour; the centre comes from a circle
// fitted to the edge against the dark room (FitSplitSilhouette). On a half
// circle's arc the centre along the arc's middle is what the edge points'
// errors move most (0.11 px rms there, 0.05 across): their bias follows
// the light (0.08 px inwards on the lit side, 0.17 on the far side), and
// the silhouette is an ellipse off the optical axis, which no circle
// fitted to half of it centres. The bounds below hold what is reached.
TEST(SegmentClutter, MarkersHalfOverRegionsOfTheirOwnHue) {
  // The marker is found by brightness, its centroid unbiased, and one that
  // cannot be placed is not reported at all (a split mask without an
  // outline fit fell 1.5-1.9 px short on the region's side, 4 times in
  // 120, before MeasureSplit refused it).
  const HalfOverlapResult res = HalfOverlapScenes(0.45);  // the renderer's default shading
  ASSERT_GE(res.expected, 100);
  EXPECT_EQ(res.off, 0);
  EXPECT_GE(res.found * 100, res.expected * 99);  // 120/120 (112 before the 1.3x genuine test)
  EXPECT_LE(res.rms, 0.125);
  EXPECT_LE(res.max_err, 0.33);
}

TEST(SegmentClutter, MarkersHalfOverRegionsWithTheLensKnown) {
  // The same scenes, the segmenter given the camera's intrinsics: the
  // outline is fitted as the cone of rays grazing the sphere, projected
  // through the lens, not as a circle (issue 14's 0.1 px met).
  const HalfOverlapResult res = HalfOverlapScenes(0.45, true);
  ASSERT_GE(res.expected, 100);
  EXPECT_EQ(res.off, 0);
  EXPECT_GE(res.found * 100, res.expected * 99);
  EXPECT_LE(res.rms, 0.1);       // 0.093
  EXPECT_LE(res.max_err, 0.25);  // 0.216
}

TEST(SegmentClutter, MarkersHalfOverRegionsUnderFlatterLight) {
  // Ambient 0.65: the limb is only a little darker than the region, and
  // the grown mask falls short of it by less, so it agreed with the
  // outline fit within 0.3 px while 0.2-0.3 px off (0.123 px rms when
  // MeasureSplit took such a mask; 0.082 now it takes one within 0.15 px).
  const HalfOverlapResult res = HalfOverlapScenes(0.65);
  ASSERT_GE(res.expected, 100);
  EXPECT_EQ(res.off, 0);
  EXPECT_GE(res.found * 100, res.expected * 99);
  EXPECT_LE(res.rms, 0.095);
  EXPECT_LE(res.max_err, 0.25);
}

TEST(SegmentClutter, LargeMarkerColouredRectanglesHideNothing) {
  // A dozen dark rectangles of marker colours (every pixel passes the
  // colour test): markers found (those touching a rectangle by the
  // brightness split), none invented. Measured: 118/120, max 0.20 px (the
  // worst found by the outline fit of a split marker; 117/120 and 0.26 px
  // before its rays placed their edges twice; 116/120 and 0.125 px without
  // the fit; before the split and the coarse gate: 85% in the 1080p
  // benchmark).
  SceneOptions options;
  options.clutter_rects = 12;
  options.seed = 9;
  const SceneRenderer renderer(TestCamera(), options);
  const ProbePath path(renderer.camera(), PathKind::kRandom, 380.0, 4, core::ThesisProbe());
  const ColorLut lut(DefaultMarkerConfig());
  int expected = 0, found = 0, false_markers = 0;
  double max_err = 0;
  for (int frame = 0; frame < 30; ++frame) {
    const auto pose = path.WorldFromTool(frame * 0.41);
    std::vector<MarkerTruth> truth;
    const cv::Mat img = renderer.Render(SceneRenderer::ToolSpheres(core::ThesisProbe(), pose),
                                        0.9 + 0.1 * std::sin(frame), frame, frame, &truth, &pose);
    const Segmentation seg = SegmentFrame(img, lut);
    for (const auto& m : seg.markers) {
      bool near = false;
      for (const auto& t : truth) near |= t.id == m.id && std::hypot(m.u - t.u, m.v - t.v) < 1;
      false_markers += near ? 0 : 1;
    }
    for (const auto& t : truth) {
      if (!t.in_image || t.visible_fraction < 0.999) continue;
      ++expected;
      double err = 0;
      if (CountNear(seg, t.id, t.u, t.v, 1.0, &err) == 1) {
        ++found;
        max_err = std::max(max_err, err);
      }
    }
  }
  std::printf("clutter rects: %d/%d found, max %.4f px, %d false\n", found, expected, max_err,
              false_markers);
  ASSERT_GE(expected, 100);
  EXPECT_GE(found, expected * 95 / 100);
  EXPECT_LE(max_err, 0.25);
  EXPECT_EQ(false_markers, 0);
}

TEST(SegmentClutter, SpeckleAtTheValueThresholdIsFaintAndMarkersStayFound) {
  // A large blue rectangle at V 47 (the default v_min is 50, noise 2
  // levels, the table's cells 4 levels wide): it shatters into fragments,
  // which the peak margin drops as faint, unmeasured; the probe's spheres
  // beside it are still found to the usual accuracy.
  const core::Camera camera = TestCamera();
  SceneOptions plain;
  plain.clutter = 0;
  const SceneRenderer first(camera, plain);
  cv::Mat background = first.background().clone();
  const cv::Rect patch(20, 20, 180, 440);
  cv::rectangle(background, patch, HueAtValue(3, 47), cv::FILLED);
  SceneOptions with_patch = plain;
  with_patch.photo = background;
  const SceneRenderer renderer(camera, with_patch);
  const auto pose =
      ProbePath(camera, PathKind::kStatic, 380.0, 1, core::ThesisProbe()).WorldFromTool(0);
  std::vector<MarkerTruth> truth;
  const cv::Mat img =
      renderer.Render(SceneRenderer::ToolSpheres(core::ThesisProbe(), pose), 1.0, 0, 0, &truth);
  for (const int step : {4, 1}) {
    SegmentOptions options;
    options.coarse_step = step;
    const Segmentation seg = SegmentFrame(img, ColorLut(DefaultMarkerConfig()), options);
    ASSERT_EQ(seg.markers.size(), 4u) << "step " << step;
    for (const auto& t : truth) {
      double err = 1;
      EXPECT_EQ(CountNear(seg, t.id, t.u, t.v, 1.0, &err), 1) << t.id;
      EXPECT_LE(err, 0.15) << t.id;
    }
    int faint = 0, measured = 0;
    for (const Blob& b : seg.blobs) {
      if ((b.bbox & patch) != b.bbox) continue;
      faint += b.verdict == BlobVerdict::kFaint ? 1 : 0;
      // Faint, too small, or (larger than any refined fragment) decided
      // from its coarse samples: none measured at full resolution.
      const bool unmeasured = b.verdict == BlobVerdict::kFaint ||
                              b.verdict == BlobVerdict::kTooSmall ||
                              b.pixel_count > options.refine_area_px;
      measured += unmeasured ? 0 : 1;
    }
    EXPECT_GT(faint, 0) << "step " << step;
    EXPECT_EQ(measured, 0) << "step " << step;
  }
  // Without the margin the same fragments are labelled and measured.
  SegmentOptions no_margin;
  no_margin.peak_margin_v = 0;
  int faint = 0;
  for (const Blob& b : SegmentFrame(img, ColorLut(DefaultMarkerConfig()), no_margin).blobs)
    faint += b.verdict == BlobVerdict::kFaint ? 1 : 0;
  EXPECT_EQ(faint, 0);
}

const char kPhotoDir[] = "/usr/share/doc/opencv-doc/examples/data";
// A fruit bowl, fur, a street, a room, a face, foliage (the benchmark
// uses twelve, at 1080p).
const char* const kPhotos[] = {"fruits.jpg", "baboon.jpg", "building.jpg",
                               "home.jpg",   "messi5.jpg", "squirrel_cls.jpg"};

TEST(SegmentClutter, PhotographsWithAndWithoutSpheres) {
  if (!std::filesystem::exists(std::string(kPhotoDir) + "/fruits.jpg"))
    GTEST_SKIP() << "opencv-doc sample images not installed (" << kPhotoDir << ")";
  const ColorLut lut(DefaultMarkerConfig());
  int expected = 0, found = 0, false_markers = 0, empty_frames = 0;
  double max_err = 0;
  uint64_t seed = 1;
  for (const char* name : kPhotos) {
    SceneOptions options;
    options.photo = cv::imread(std::string(kPhotoDir) + "/" + name);
    ASSERT_FALSE(options.photo.empty()) << name;
    options.clutter = 0;
    options.seed = seed++;
    const SceneRenderer renderer(TestCamera(), options);
    const ProbePath path(renderer.camera(), PathKind::kRandom, 380.0, seed, core::ThesisProbe());
    for (int frame = 0; frame < 5; ++frame) {
      const auto pose = path.WorldFromTool(frame * 1.7);
      std::vector<MarkerTruth> truth;
      const cv::Mat img = renderer.Render(SceneRenderer::ToolSpheres(core::ThesisProbe(), pose),
                                          1.0, frame, 0, &truth, &pose);
      const Segmentation seg = SegmentFrame(img, lut);
      for (const auto& t : truth) {
        if (!t.in_image || t.visible_fraction < 0.999) continue;
        ++expected;
        double err = 0;
        if (CountNear(seg, t.id, t.u, t.v, 1.0, &err) == 1) {
          ++found;
          max_err = std::max(max_err, err);
        }
      }
      // The photograph alone (other noise, other light): any marker is false.
      const cv::Mat bare = renderer.Render({}, 0.8 + 0.1 * frame, 5 * frame, 3, nullptr);
      false_markers += static_cast<int>(SegmentFrame(bare, lut).markers.size());
      ++empty_frames;
    }
  }
  std::printf("photographs: %d/%d found, max %.4f px; %d false markers in %d frames\n", found,
              expected, max_err, false_markers, empty_frames);
  // Measured: 96/120 found (a sphere over a same-hue patch as bright as
  // itself cannot be cut out), max 0.31 px (over strong texture), 0 false
  // in 30 frames (1 with the min_area of 20 px before).
  ASSERT_GE(expected, 90);
  EXPECT_GE(found, expected * 80 / 100);
  EXPECT_LE(max_err, 0.4);
  EXPECT_LE(false_markers * 10, empty_frames);  // at most one false marker in ten frames
}

// Twelve green spheres in a grid, as a calibration frame of one colour.
std::vector<Sphere> GreenGrid() {
  std::vector<Sphere> spheres;
  for (int i = 0; i < 12; ++i) {
    spheres.push_back({1, Eigen::Vector3d(-75 + 50.0 * (i % 4), -40 + 40.0 * (i / 4), 380), 6.35,
                       MarkerColour(1)});
  }
  return spheres;
}

TEST(SegmentClutter, SeveralMarkersOfOneColour) {
  const SceneRenderer renderer(TestCamera(), SceneOptions{});
  std::vector<MarkerTruth> truth;
  const cv::Mat img = renderer.Render(GreenGrid(), 1.0, 0, 0, &truth);
  ASSERT_EQ(truth.size(), 12u);
  // Default: one per id, and twelve equal blobs are ambiguous.
  EXPECT_TRUE(SegmentFrame(img, ColorLut(DefaultMarkerConfig())).markers.empty());
  MarkerConfig config = DefaultMarkerConfig();
  config.max_per_id = 12;
  const Segmentation seg = SegmentFrame(img, ColorLut(config));
  ASSERT_EQ(seg.markers.size(), 12u);
  for (const auto& t : truth) {
    double err = 0;
    EXPECT_EQ(CountNear(seg, 1, t.u, t.v, 1.0, &err), 1) << t.u << "," << t.v;
    EXPECT_LE(err, 0.1);
  }
  for (size_t i = 0; i < seg.markers.size(); ++i) {
    ASSERT_TRUE(seg.markers[i].quality.has_value());
    EXPECT_GT(*seg.markers[i].quality, 0.5);
    if (i > 0) {
      EXPECT_LE(*seg.markers[i].quality, *seg.markers[i - 1].quality);
    }
  }
  // Fewer allowed than there are: the best `max_per_id`, the rest outranked.
  config.max_per_id = 5;
  const Segmentation five = SegmentFrame(img, ColorLut(config));
  EXPECT_EQ(five.markers.size(), 5u);
  int outranked = 0;
  for (const Blob& b : five.blobs) outranked += b.verdict == BlobVerdict::kOutranked ? 1 : 0;
  EXPECT_EQ(outranked, 7);
}

TEST(SegmentClutter, QualityPrefersShadedSpheresOverTexturedDiscs) {
  // Rendered spheres score high; a disc of marker green with a texture
  // (fur, print) or a mottled hue is round but scores low, and is dropped.
  const SceneRenderer renderer(TestCamera(), SceneOptions{});
  const auto pose = ProbePath(renderer.camera(), PathKind::kStatic, 380.0, 1, core::ThesisProbe())
                        .WorldFromTool(0);
  cv::Mat img =
      renderer.Render(SceneRenderer::ToolSpheres(core::ThesisProbe(), pose), 1.0, 0, 0, nullptr);
  Segmentation seg = SegmentFrame(img, ColorLut(DefaultMarkerConfig()));
  ASSERT_EQ(seg.markers.size(), 4u);
  for (const auto& m : seg.markers) EXPECT_GT(m.quality.value_or(0), 0.6) << m.id;
  // Textured and mottled discs of green, away from the probe.
  cv::Mat discs(480, 640, CV_8UC3, cv::Scalar(20, 20, 20));
  cv::RNG rng(3);
  for (int k = 0; k < 2; ++k) {
    const cv::Point c(120 + 400 * k, 380);
    for (int y = c.y - 14; y <= c.y + 14; ++y) {
      for (int x = c.x - 14; x <= c.x + 14; ++x) {
        if (std::hypot(x - c.x, y - c.y) > 13.5) continue;
        const double t = rng.uniform(0.0, 1.0);
        // k = 0: brightness texture; k = 1: hue mottled between green and yellow-green.
        discs.at<cv::Vec3b>(y, x) =
            k == 0 ? cv::Vec3b(40, cv::saturate_cast<uint8_t>(110 + 110 * t), 40)
                   : cv::Vec3b(40, 190, cv::saturate_cast<uint8_t>(40 + 90 * t));
      }
    }
  }
  // The default min_quality is 0 (JPEG frames score low); a room full of
  // texture sets it.
  MarkerConfig strict = DefaultMarkerConfig();
  for (auto& m : strict.markers) m.min_quality = 0.25;
  seg = SegmentFrame(discs, ColorLut(strict));
  EXPECT_TRUE(seg.markers.empty());
  // The brightness-textured disc is round and scores low; the mottled one
  // is low quality, or not round where its yellow-green pixels leave holes
  // in its green mask (the brightness split, which used to measure its
  // green core, runs only on flat regions).
  std::vector<BlobVerdict> verdict_at(2, BlobVerdict::kAccepted);
  for (const Blob& b : seg.blobs) {
    if (b.pixel_count < 100) continue;
    verdict_at[b.bbox.x < 320 ? 0 : 1] = b.verdict;
  }
  EXPECT_EQ(verdict_at[0], BlobVerdict::kLowQuality) << ToString(verdict_at[0]);
  EXPECT_TRUE(verdict_at[1] == BlobVerdict::kLowQuality || verdict_at[1] == BlobVerdict::kNotRound)
      << ToString(verdict_at[1]);
}

TEST(SegmentClutter, MaxPerIdAndMinQualityInTheConfig) {
  auto c = ParseMarkerConfig(R"({"max_per_id":12})", "config");
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->max_per_id, 12);
  EXPECT_EQ(c->markers.size(), 4u);  // the base's markers stay
  c = ParseMarkerConfig(R"({"markers":[{"id":1,"min_quality":0.5}],"max_per_id":2})", "config");
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->Find(1)->min_quality, 0.5);
  auto round_trip = ParseMarkerConfig(ToJson(*c).dump(), "rt", MarkerConfig{});
  ASSERT_TRUE(round_trip.ok()) << round_trip.error().message;
  EXPECT_EQ(round_trip->max_per_id, 2);
  EXPECT_EQ(round_trip->Find(1)->min_quality, 0.5);
  const auto error = [](const std::string& text) {
    auto r = ParseMarkerConfig(text, "config");
    return r.ok() ? std::string("(accepted)") : r.error().message;
  };
  EXPECT_NE(error(R"({"max_per_id":0})").find("max_per_id"), std::string::npos);
  EXPECT_NE(error(R"({"max_per_id":1.5})").find("max_per_id"), std::string::npos);
  EXPECT_NE(error(R"({"markers":[{"id":1,"min_quality":2}]})").find("min_quality"),
            std::string::npos);
}

}  // namespace
}  // namespace station::agent
