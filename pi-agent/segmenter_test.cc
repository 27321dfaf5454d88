// Segmentation accuracy on rendered frames against ground truth, shape
// filters, ambiguity handling and the lookup table against cv::inRange.
#include "pi-agent/segmenter.h"

#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/imgproc.hpp>
#include <random>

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

const core::MarkerObservation* FindMarker(const Segmentation& s, int id) {
  for (const auto& m : s.markers) {
    if (m.id == id) return &m;
  }
  return nullptr;
}

TEST(SegmentFrame, SubPixelCentroidsOnRenderedProbe) {
  SceneOptions options;
  options.noise_sigma = 2.0;
  options.seed = 7;
  const SceneRenderer renderer(TestCamera(), options);
  const ProbePath path(renderer.camera(), PathKind::kRandom, 380.0, 11, core::ThesisProbe());
  const ColorLut lut(DefaultMarkerConfig());
  double sum_sq = 0, max_err = 0;
  int n = 0, missed = 0;
  for (int frame = 0; frame < 40; ++frame) {
    const double t = frame * 0.37;
    const auto pose = path.WorldFromTool(t);
    std::vector<MarkerTruth> truth;
    const cv::Mat img =
        renderer.Render(SceneRenderer::ToolSpheres(core::ThesisProbe(), pose),
                        0.85 + 0.15 * std::sin(t), frame * 13, frame * 7, &truth, &pose);
    const Segmentation seg = SegmentFrame(img, lut);
    for (const auto& tr : truth) {
      if (!tr.in_image || tr.visible_fraction < 0.999) continue;
      ASSERT_GE(tr.radius_px, 8.0);
      const auto* m = FindMarker(seg, tr.id);
      if (m == nullptr) {
        ++missed;
        for (const auto& b : seg.blobs) {
          if (b.id == tr.id)
            ADD_FAILURE() << "frame " << frame << " id " << tr.id << ": " << ToString(b.verdict)
                          << " circ " << b.circularity << " aspect " << b.aspect;
        }
        continue;
      }
      const double e2 = (m->u - tr.u) * (m->u - tr.u) + (m->v - tr.v) * (m->v - tr.v);
      sum_sq += e2;
      max_err = std::max(max_err, std::sqrt(e2));
      ++n;
    }
  }
  const double rms = std::sqrt(sum_sq / std::max(1, n));
  std::printf("markers %d missed %d rms %.4f max %.4f\n", n, missed, rms, max_err);
  EXPECT_EQ(missed, 0);
  EXPECT_GT(n, 100);
  EXPECT_LE(rms, 0.1);
}

// The probe at a fixed pose, 10+ px markers, for the occlusion tests.
core::RigidTransform FixedPose(const core::Camera& camera) {
  return ProbePath(camera, PathKind::kStatic, 380.0, 1, core::ThesisProbe()).WorldFromTool(0);
}

double Distance(const core::MarkerObservation& m, const MarkerTruth& t) {
  return std::hypot(m.u - t.u, m.v - t.v);
}

const MarkerTruth* FindTruth(const std::vector<MarkerTruth>& truth, int id) {
  for (const auto& t : truth) {
    if (t.id == id) return &t;
  }
  return nullptr;
}

TEST(SegmentFrame, PlainMaskCentroidIsWorseThanEdgeWeighted) {
  // Guards the edge-coverage weighting: the centroid of the labelled pixels
  // alone is measurably worse on the same frames.
  const SceneRenderer renderer(TestCamera(), SceneOptions{});
  const ProbePath path(renderer.camera(), PathKind::kFigure8, 380.0, 3, core::ThesisProbe());
  const ColorLut lut(DefaultMarkerConfig());
  double weighted = 0, plain = 0;
  int n = 0;
  for (int frame = 0; frame < 12; ++frame) {
    const auto pose = path.WorldFromTool(frame * 0.61);
    std::vector<MarkerTruth> truth;
    const cv::Mat img = renderer.Render(SceneRenderer::ToolSpheres(core::ThesisProbe(), pose), 1.0,
                                        frame, frame, &truth);
    const Segmentation seg = SegmentFrame(img, lut);
    for (const Blob& b : seg.blobs) {
      const MarkerTruth* t = FindTruth(truth, b.id);
      if (b.verdict != BlobVerdict::kAccepted || t == nullptr || t->visible_fraction < 0.999)
        continue;
      // Plain centroid of the blob's labelled pixels.
      double sx = 0, sy = 0, c = 0;
      for (int y = b.bbox.y; y < b.bbox.y + b.bbox.height; ++y) {
        for (int x = b.bbox.x; x < b.bbox.x + b.bbox.width; ++x) {
          const auto p = img.at<cv::Vec3b>(y, x);
          if (lut.Label(p[0], p[1], p[2]) == b.id) {
            sx += x;
            sy += y;
            c += 1;
          }
        }
      }
      plain += std::pow(sx / c - t->u, 2) + std::pow(sy / c - t->v, 2);
      weighted += std::pow(b.u - t->u, 2) + std::pow(b.v - t->v, 2);
      ++n;
    }
  }
  ASSERT_GT(n, 30);
  EXPECT_LT(std::sqrt(weighted / n), 0.6 * std::sqrt(plain / n));
}

TEST(SegmentFrame, NoDetectionOnNonRoundClutterOfMarkerHues) {
  SceneOptions options;
  options.decoys = 48;  // bars, rings, crosses and rotated squares in all four hues
  for (uint64_t seed = 1; seed <= 4; ++seed) {
    options.seed = seed;
    const SceneRenderer renderer(TestCamera(), options);
    std::vector<MarkerTruth> truth;
    const cv::Mat img = renderer.Render({}, 1.0, 0, 0, &truth);
    const Segmentation seg = SegmentFrame(img, ColorLut(DefaultMarkerConfig()));
    int big = 0;
    for (const Blob& b : seg.blobs) big += b.pixel_count >= 20 ? 1 : 0;
    EXPECT_GT(big, 10) << "seed " << seed << ": the decoys were not even segmented";
    EXPECT_TRUE(seg.markers.empty()) << "seed " << seed << ": " << seg.markers.size()
                                     << " false detections, first id " << seg.markers.front().id;
  }
}

TEST(SegmentFrame, DecoysNeverCauseAWrongCentroid) {
  SceneOptions options;
  options.decoys = 16;
  options.seed = 5;
  const SceneRenderer renderer(TestCamera(), options);
  const ProbePath path(renderer.camera(), PathKind::kRandom, 380.0, 5, core::ThesisProbe());
  const ColorLut lut(DefaultMarkerConfig());
  int reported = 0, visible = 0;
  for (int frame = 0; frame < 20; ++frame) {
    const auto pose = path.WorldFromTool(frame * 0.5);
    std::vector<MarkerTruth> truth;
    const cv::Mat img = renderer.Render(SceneRenderer::ToolSpheres(core::ThesisProbe(), pose), 1.0,
                                        frame, 0, &truth);
    const Segmentation seg = SegmentFrame(img, lut);
    for (const auto& t : truth) visible += (t.in_image && t.visible_fraction > 0.999) ? 1 : 0;
    for (const auto& m : seg.markers) {
      const MarkerTruth* t = FindTruth(truth, m.id);
      ASSERT_NE(t, nullptr);
      EXPECT_LT(Distance(m, *t), 0.3) << "frame " << frame << " id " << m.id;
      ++reported;
    }
  }
  // A decoy touching a marker merges with it and hides it; most stay clear.
  EXPECT_GE(reported, visible * 8 / 10);
}

TEST(SegmentFrame, DuplicateMarkerReportsNothingForThatId) {
  const SceneRenderer renderer(TestCamera(), SceneOptions{});
  const auto pose = FixedPose(renderer.camera());
  auto spheres = SceneRenderer::ToolSpheres(core::ThesisProbe(), pose);
  Sphere twin = spheres[0];  // id 1, green
  twin.centre_in_world += Eigen::Vector3d(-70, 40, 10);
  spheres.push_back(twin);
  std::vector<MarkerTruth> truth;
  const cv::Mat img = renderer.Render(spheres, 1.0, 0, 0, &truth);
  const Segmentation seg = SegmentFrame(img, ColorLut(DefaultMarkerConfig()));
  EXPECT_EQ(FindMarker(seg, 1), nullptr);
  for (int id : {2, 3, 4}) EXPECT_NE(FindMarker(seg, id), nullptr) << id;
  int ambiguous = 0;
  for (const Blob& b : seg.blobs) ambiguous += b.verdict == BlobVerdict::kAmbiguous ? 1 : 0;
  EXPECT_EQ(ambiguous, 2);
}

TEST(SegmentFrame, MuchSmallerDuplicateIsOutranked) {
  const SceneRenderer renderer(TestCamera(), SceneOptions{});
  const auto pose = FixedPose(renderer.camera());
  auto spheres = SceneRenderer::ToolSpheres(core::ThesisProbe(), pose);
  Sphere speck = spheres[0];
  speck.centre_in_world += Eigen::Vector3d(-70, 40, 10);
  speck.radius_mm *= 0.4;
  spheres.push_back(speck);
  std::vector<MarkerTruth> truth;
  const cv::Mat img = renderer.Render(spheres, 1.0, 0, 0, &truth);
  const Segmentation seg = SegmentFrame(img, ColorLut(DefaultMarkerConfig()));
  const auto* m = FindMarker(seg, 1);
  ASSERT_NE(m, nullptr);
  EXPECT_LT(Distance(*m, truth[0]), 0.1);
}

TEST(SegmentFrame, PartlyOccludedMarkerIsDroppedRatherThanWrong) {
  const SceneRenderer renderer(TestCamera(), SceneOptions{});
  const auto pose = FixedPose(renderer.camera());
  const auto markers = SceneRenderer::ToolSpheres(core::ThesisProbe(), pose);
  const ColorLut lut(DefaultMarkerConfig());
  const Eigen::Vector3d c = markers[2].centre_in_world;  // id 3, blue
  int dropped_heavy = 0, heavy = 0;
  for (double shift = 3.0; shift <= 13.0; shift += 0.25) {
    // A grey 6 mm ball 40 mm in front of the marker, slid across it.
    auto spheres = markers;
    Sphere occluder;
    occluder.radius_mm = 6.0;
    occluder.centre_in_world =
        c * (1.0 - 40.0 / c.norm()) + Eigen::Vector3d(shift * 0.6, shift * 0.8, 0) * 0.9;
    occluder.bgr = {70, 70, 72};
    spheres.push_back(occluder);
    std::vector<MarkerTruth> truth;
    const cv::Mat img = renderer.Render(spheres, 1.0, 3, 4, &truth);
    const MarkerTruth& t = *FindTruth(truth, 3);
    const auto seg = SegmentFrame(img, lut);
    const auto* m = FindMarker(seg, 3);
    if (t.visible_fraction > 0.999) continue;
    if (m != nullptr) {
      // A bite of up to ~3% of the silhouette can pass the shape filters; its
      // bias stays below a third of a pixel. Anything larger is dropped.
      EXPECT_LT(Distance(*m, t), 0.35)
          << "visible " << t.visible_fraction << ": a wrong centroid was reported";
    }
    if (t.visible_fraction < 0.85) {
      ++heavy;
      dropped_heavy += m == nullptr ? 1 : 0;
    }
  }
  EXPECT_GT(heavy, 3);
  EXPECT_EQ(dropped_heavy, heavy);
}

TEST(SegmentFrame, CoarseStepFindsTheSameMarkers) {
  SceneOptions options;
  options.decoys = 8;
  const SceneRenderer renderer(TestCamera(), options);
  const ProbePath path(renderer.camera(), PathKind::kFigure8, 380.0, 9, core::ThesisProbe());
  const ColorLut lut(DefaultMarkerConfig());
  SegmentOptions full;
  full.coarse_step = 1;
  for (int frame = 0; frame < 8; ++frame) {
    const auto pose = path.WorldFromTool(frame);
    const cv::Mat img = renderer.Render(SceneRenderer::ToolSpheres(core::ThesisProbe(), pose), 1.0,
                                        frame, 1, nullptr);
    const auto a = SegmentFrame(img, lut, full), b = SegmentFrame(img, lut);
    ASSERT_EQ(a.markers.size(), b.markers.size()) << "frame " << frame;
    for (size_t i = 0; i < a.markers.size(); ++i) {
      EXPECT_EQ(a.markers[i].id, b.markers[i].id);
      EXPECT_NEAR(a.markers[i].u, b.markers[i].u, 1e-9);
      EXPECT_NEAR(a.markers[i].v, b.markers[i].v, 1e-9);
    }
  }
}

TEST(SegmentFrame, EmptyAndUniformFrames) {
  const ColorLut lut(DefaultMarkerConfig());
  EXPECT_TRUE(SegmentFrame(cv::Mat(0, 0, CV_8UC3), lut).markers.empty());
  EXPECT_TRUE(SegmentFrame(cv::Mat(48, 64, CV_8UC3, cv::Scalar(20, 20, 20)), lut).markers.empty());
  // A frame entirely of marker green is one huge blob: above max_area? No,
  // but it is not a disc either (a rectangle), so nothing is reported.
  EXPECT_TRUE(SegmentFrame(cv::Mat(48, 64, CV_8UC3, cv::Scalar(40, 200, 40)), lut).markers.empty());
  EXPECT_THROW(SegmentFrame(cv::Mat(8, 8, CV_8UC1), lut), core::CheckFailure);
}

TEST(Segmenter, UpdateConfigSwapsThresholds) {
  const SceneRenderer renderer(TestCamera(), SceneOptions{});
  const auto pose = FixedPose(renderer.camera());
  const cv::Mat img =
      renderer.Render(SceneRenderer::ToolSpheres(core::ThesisProbe(), pose), 1.0, 0, 0, nullptr);
  Segmenter segmenter(DefaultMarkerConfig());
  EXPECT_EQ(segmenter.Segment(img).markers.size(), 4u);
  auto narrowed = MarkerConfigFromJson(
      nlohmann::json::parse(R"({"type":"config","markers":[{"id":1,"h":[90,95]}]})"), "config",
      segmenter.config());
  ASSERT_TRUE(narrowed.ok()) << narrowed.error().message;
  ASSERT_TRUE(segmenter.UpdateConfig(*narrowed).ok());
  const auto seg = segmenter.Segment(img);
  EXPECT_EQ(seg.markers.size(), 3u);
  EXPECT_EQ(FindMarker(seg, 1), nullptr);
  MarkerConfig bad = DefaultMarkerConfig();
  bad.markers[0].s_min = 300;
  EXPECT_FALSE(segmenter.UpdateConfig(bad).ok());
  EXPECT_EQ(segmenter.Segment(img).markers.size(), 3u);  // the old table stays
}

TEST(ColorLut, AgreesWithCvtColorAndInRange) {
  const MarkerConfig config = DefaultMarkerConfig();
  const ColorLut lut(config);
  // Reference labels: cv::cvtColor + cv::inRange per marker, as the thesis
  // does, with the red range split at the hue wrap.
  const auto reference = [&](const cv::Mat& bgr) {
    cv::Mat hsv, labels(bgr.size(), CV_8U, cv::Scalar(0));
    cv::cvtColor(bgr, hsv, cv::COLOR_BGR2HSV);
    for (size_t k = config.markers.size(); k-- > 0;) {  // first marker wins: paint it last
      const MarkerSpec& m = config.markers[k];
      cv::Mat mask, mask2;
      if (m.h_min <= m.h_max) {
        cv::inRange(hsv, cv::Scalar(m.h_min, m.s_min, m.v_min),
                    cv::Scalar(m.h_max, m.s_max, m.v_max), mask);
      } else {
        cv::inRange(hsv, cv::Scalar(m.h_min, m.s_min, m.v_min), cv::Scalar(179, m.s_max, m.v_max),
                    mask);
        cv::inRange(hsv, cv::Scalar(0, m.s_min, m.v_min), cv::Scalar(m.h_max, m.s_max, m.v_max),
                    mask2);
        mask |= mask2;
      }
      labels.setTo(static_cast<int>(k + 1), mask);
    }
    return labels;
  };
  // Every representative colour (4k + 2 per channel): exact agreement.
  cv::Mat reps(ColorLut::kCells * ColorLut::kCells, ColorLut::kCells, CV_8UC3);
  for (int i = 0; i < reps.rows; ++i) {
    for (int r = 0; r < reps.cols; ++r) {
      reps.at<cv::Vec3b>(i, r) = cv::Vec3b(static_cast<uint8_t>((i / ColorLut::kCells) * 4 + 2),
                                           static_cast<uint8_t>((i % ColorLut::kCells) * 4 + 2),
                                           static_cast<uint8_t>(r * 4 + 2));
    }
  }
  const cv::Mat ref = reference(reps);
  int mismatches = 0, marker_pixels = 0;
  for (int i = 0; i < reps.rows; ++i) {
    for (int r = 0; r < reps.cols; ++r) {
      const auto p = reps.at<cv::Vec3b>(i, r);
      mismatches += lut.Label(p[0], p[1], p[2]) != ref.at<uint8_t>(i, r) ? 1 : 0;
      marker_pixels += ref.at<uint8_t>(i, r) != 0 ? 1 : 0;
    }
  }
  EXPECT_EQ(mismatches, 0);
  EXPECT_GT(marker_pixels, 1000);
  // Arbitrary colours: disagreement only next to range boundaries (< 2%).
  cv::Mat random(512, 512, CV_8UC3);
  cv::RNG rng(42);
  rng.fill(random, cv::RNG::UNIFORM, 0, 256);
  const cv::Mat ref2 = reference(random);
  int differ = 0;
  for (int y = 0; y < random.rows; ++y) {
    for (int x = 0; x < random.cols; ++x) {
      const auto p = random.at<cv::Vec3b>(y, x);
      differ += lut.Label(p[0], p[1], p[2]) != ref2.at<uint8_t>(y, x) ? 1 : 0;
    }
  }
  EXPECT_LT(differ, random.total() / 50);
}

TEST(BgrToHsv, MatchesOpenCvConventions) {
  EXPECT_EQ(BgrToHsv(0, 0, 255)[0], 0);     // red
  EXPECT_EQ(BgrToHsv(0, 255, 0)[0], 60);    // green
  EXPECT_EQ(BgrToHsv(255, 0, 0)[0], 120);   // blue
  EXPECT_EQ(BgrToHsv(0, 255, 255)[0], 30);  // yellow
  EXPECT_EQ(BgrToHsv(10, 10, 10)[1], 0);
}

TEST(MarkerConfig, DefaultsAreValidAndSeparate) {
  const MarkerConfig c = DefaultMarkerConfig();
  ASSERT_TRUE(c.Validate().ok());
  ASSERT_EQ(c.markers.size(), 4u);
  for (int id = 1; id <= 4; ++id) {
    const cv::Vec3b bgr = MarkerColour(id);
    const auto hsv = BgrToHsv(bgr[0], bgr[1], bgr[2]);
    for (const auto& m : c.markers)
      EXPECT_EQ(m.Contains(hsv[0], hsv[1], hsv[2]), m.id == id) << id << " in " << m.name;
  }
  EXPECT_TRUE(c.Find(4)->HueContains(178));
  EXPECT_TRUE(c.Find(4)->HueContains(3));
  EXPECT_FALSE(c.Find(4)->HueContains(90));
}

TEST(MarkerConfig, ParsesAndMergesPartialUpdates) {
  auto c = ParseMarkerConfig(
      R"({"markers":[{"id":2,"v":[80,255],"min_area":40},{"id":9,"name":"violet","h":[140,160]}]})",
      "agent.json");
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->markers.size(), 5u);
  EXPECT_EQ(c->Find(2)->v_min, 80);
  EXPECT_EQ(c->Find(2)->h_min, 20);  // kept from the default
  EXPECT_EQ(c->Find(2)->min_area_px, 40);
  EXPECT_EQ(c->Find(9)->name, "violet");
  auto round_trip = ParseMarkerConfig(ToJson(*c).dump(), "rt", MarkerConfig{});
  ASSERT_TRUE(round_trip.ok()) << round_trip.error().message;
  EXPECT_EQ(round_trip->markers.size(), 5u);
  EXPECT_EQ(round_trip->Find(9)->h_max, 160);
}

TEST(MarkerConfig, BadFilesGiveClearErrors) {
  const auto error = [](const std::string& text) {
    auto c = ParseMarkerConfig(text, "agent.json");
    return c.ok() ? std::string("(accepted)") : c.error().message;
  };
  EXPECT_EQ(error("{\"markers\": [\n  {\"id\": 1,}\n]}").rfind("agent.json:2:", 0), 0u)
      << error("{\"markers\": [\n  {\"id\": 1,}\n]}");
  EXPECT_NE(error(R"({"markers":[{"id":1,"h":[0,200]}]})").find("markers[0].h"), std::string::npos);
  EXPECT_NE(error(R"({"markers":[{"id":1,"h":[10]}]})").find("two integers"), std::string::npos);
  EXPECT_NE(error(R"({"markers":[{"id":1},{"id":1}]})").find("duplicate"), std::string::npos);
  EXPECT_NE(error(R"({"markers":[{"id":0}]})").find("1..255"), std::string::npos);
  EXPECT_NE(error(R"({"markers":[{"id":1,"s":[200,100]}]})").find(".s"), std::string::npos);
  EXPECT_NE(error(R"({"markers":[{"id":1,"min_circularity":2}]})").find("min_circularity"),
            std::string::npos);
  EXPECT_NE(error(R"({"marker":[]})").find("markers"), std::string::npos);
  EXPECT_NE(error("[1,2]").find("object"), std::string::npos);
}

}  // namespace
}  // namespace station::agent
