// Segmentation accuracy on rendered frames against ground truth, shape
// filters, ambiguity handling and the lookup table against cv::inRange.
#include "pi-agent/segmenter.h"

#include <cmath>
#include <random>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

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
    const cv::Mat img = renderer.Render(SceneRenderer::ToolSpheres(core::ThesisProbe(), pose),
                                        0.85 + 0.15 * std::sin(t), frame * 13, frame * 7, &truth, &pose);
    const Segmentation seg = SegmentFrame(img, lut);
    for (const auto& tr : truth) {
      if (!tr.in_image || tr.visible_fraction < 0.999) continue;
      ASSERT_GE(tr.radius_px, 8.0);
      const auto* m = FindMarker(seg, tr.id);
      if (m == nullptr) {
        ++missed;
        for (const auto& b : seg.blobs) {
          if (b.id == tr.id) ADD_FAILURE() << "frame " << frame << " id " << tr.id << ": " << ToString(b.verdict)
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

}  // namespace
}  // namespace station::agent
