// Tests of the CT view provider: P through the registration, default
// placement of the CT in the workspace, rendering and its errors.
#include "server/views/ct_view_provider.h"

#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "ct/carm_geometry.h"
#include "ct/downsample.h"
#include "ct/jpeg.h"
#include "server/net/http_types.h"
#include "server/net/router.h"
#include "tests/support/matchers.h"
#include "tests/support/synthetic_rig.h"

namespace station::server::views {
namespace {

using station::testing::EigenNear;

// A 40x40x40 water cube at 2 mm with a bone ball off centre.
ct::Volume SmallVolume() {
  std::vector<float> hu(40 * 40 * 40, -1000.0f);
  for (int k = 0; k < 40; ++k) {
    for (int j = 0; j < 40; ++j) {
      for (int i = 0; i < 40; ++i) {
        const double r2 = (i - 28) * (i - 28) + (j - 20) * (j - 20) + (k - 20) * (k - 20);
        float v = (i > 4 && i < 36 && j > 4 && j < 36 && k > 4 && k < 36) ? 0.0f : -1000.0f;
        if (r2 < 16) v = 800.0f;
        hu[static_cast<size_t>(i + 40 * (j + 40 * k))] = v;
      }
    }
  }
  return ct::Volume({40, 40, 40}, {2, 2, 2}, Eigen::Matrix3d::Identity(), {-40, -40, -40}, hu,
                    "test");
}

CtViewOptions SmallOptions() {
  CtViewOptions o;
  o.width = 64;
  o.height = 64;
  return o;
}

TEST(DefaultIsocentre, IsTheBoneCentroid) {
  // The bone ball is centred at index (28, 20, 20) -> (16, 0, 0) mm.
  EXPECT_THAT(DefaultIsocentre(SmallVolume()), EigenNear(Eigen::Vector3d(16, 0, 0), 0.5));
}

TEST(DefaultCtFromWorld, PutsTheCamerasMeetingPointOnTheIsocentre) {
  const auto rig = testing::MakeRig();
  const Eigen::Vector3d iso(10, 20, 30);
  const core::RigidTransform ct_from_world = DefaultCtFromWorld(testing::RigCalibration(rig), iso);
  EXPECT_THAT(ct_from_world * rig.workspace_centre, EigenNear(iso, 1e-6));
  // World up (+z) is the patient's anterior (-y in LPS).
  EXPECT_THAT(Eigen::Vector3d(ct_from_world.rotation * Eigen::Vector3d::UnitZ()),
              EigenNear(Eigen::Vector3d(0, -1, 0), 1e-12));
}

TEST(CtViewProvider, ViewsProjectWorldPointsThroughTheRegistration) {
  core::RigidTransform ct_from_world =
      core::RigidTransform::FromQuaternion(Eigen::Quaterniond(0.9, 0.1, 0.2, -0.1), {5, -7, 3});
  auto provider = CtViewProvider::Create(SmallVolume(), ct_from_world, SmallOptions());
  ASSERT_TRUE(provider.ok()) << provider.error().message;
  const auto views = (*provider)->Views();
  ASSERT_EQ(views.size(), ct::DefaultPresets().size());
  const ct::View ap = ct::MakeView(SmallOptions().geometry, ct::DefaultPresets()[0],
                                   (*provider)->isocentre_mm(), 64, 64);
  const Eigen::Vector3d world(3, 4, 5);
  const Eigen::Vector2d expected = (ap.P * (ct_from_world * world).homogeneous()).hnormalized();
  EXPECT_THAT(Eigen::Vector2d((views[0].P * world.homogeneous()).hnormalized()),
              EigenNear(expected, 1e-9));

  // A new registration moves the views' P with it.
  (*provider)->SetCtFromWorld(core::RigidTransform::Identity());
  const Eigen::Vector2d moved = ((*provider)->Views()[0].P * world.homogeneous()).hnormalized();
  EXPECT_THAT(moved, EigenNear(Eigen::Vector2d((ap.P * world.homogeneous()).hnormalized()), 1e-9));
}

TEST(CtViewProvider, RendersPresetsAndAnyAngleAsJpeg) {
  auto provider =
      CtViewProvider::Create(SmallVolume(), core::RigidTransform::Identity(), SmallOptions());
  ASSERT_TRUE(provider.ok());
  (*provider)->StartPresetRendering();
  (*provider)->WaitForPresets();
  auto ap = (*provider)->ViewImageJpeg("ap");
  ASSERT_TRUE(ap.ok()) << ap.error().message;
  ASSERT_GT(ap->size(), 100u);
  EXPECT_EQ(static_cast<unsigned char>((*ap)[0]), 0xFF);  // JPEG SOI marker
  EXPECT_EQ(static_cast<unsigned char>((*ap)[1]), 0xD8);
  auto custom = (*provider)->RenderJpeg(30, -10);
  ASSERT_TRUE(custom.ok()) << custom.error().message;
  EXPECT_FALSE((*provider)->ViewImageJpeg("nope").ok());
  EXPECT_FALSE((*provider)->RenderJpeg(200, 0).ok());
  EXPECT_FALSE((*provider)->RenderJpeg(0, 95).ok());
  EXPECT_FALSE((*provider)->RenderJpeg(std::nan(""), 0).ok());
}

// A repeated (rounded) angle is served from the cache: the same bytes, no
// second render; a new registration keeps it (the DRR is in CT space).
TEST(CtViewProvider, CachesRendersByRoundedAngles) {
  CtViewOptions options = SmallOptions();
  options.render_cache_entries = 2;
  auto provider = CtViewProvider::Create(SmallVolume(), core::RigidTransform::Identity(), options);
  ASSERT_TRUE(provider.ok());
  CtViewProvider& p = **provider;
  EXPECT_DOUBLE_EQ(p.RoundRenderAngle(30.04), 30.0);
  EXPECT_DOUBLE_EQ(p.RoundRenderAngle(-10.06), -10.1);
  const auto first = p.RenderJpeg(30, -10);
  ASSERT_TRUE(first.ok());
  EXPECT_EQ(p.renders(), 1);
  EXPECT_EQ(p.RenderJpeg(30.04, -9.98).value(), *first);  // same rounded angles
  core::RigidTransform moved = core::RigidTransform::Identity();
  moved.translation = Eigen::Vector3d(5, 0, 0);
  p.SetCtFromWorld(moved);
  EXPECT_EQ(p.RenderJpeg(30, -10).value(), *first);
  EXPECT_EQ(p.renders(), 1);
  // Two other angles push the oldest out of a cache of two.
  ASSERT_TRUE(p.RenderJpeg(0, 0).ok());
  ASSERT_TRUE(p.RenderJpeg(10, 0).ok());
  EXPECT_EQ(p.renders(), 3);
  EXPECT_EQ(p.RenderJpeg(30, -10).value(), *first);  // rendered again, identical
  EXPECT_EQ(p.renders(), 4);
}

// Air with a 5 mm steel-dense bead (3000 HU) at index (12, 26, 18) ->
// (-16, 12, -4) mm: the only shadow in any DRR of it.
ct::Volume BeadVolume() {
  std::vector<float> hu(40 * 40 * 40, -1000.0f);
  for (int k = 0; k < 40; ++k) {
    for (int j = 0; j < 40; ++j) {
      for (int i = 0; i < 40; ++i) {
        const double r2 = (i - 12) * (i - 12) + (j - 26) * (j - 26) + (k - 18) * (k - 18);
        float v = -1000.0f;
        if (r2 <= 2.0) v = 3000.0f;
        hu[static_cast<size_t>(i + 40 * (j + 40 * k))] = v;
      }
    }
  }
  return ct::Volume({40, 40, 40}, {2, 2, 2}, Eigen::Matrix3d::Identity(), {-40, -40, -40}, hu,
                    "bead");
}

// Intensity-weighted centroid of the pixels darker than the bead's darkest
// plus a quarter of its contrast to the median (the bead's shadow).
Eigen::Vector2d DarkestSpot(const ct::Image8& image) {
  std::vector<uint8_t> sorted(image.pixels.begin(), image.pixels.end());
  std::nth_element(sorted.begin(), sorted.begin() + sorted.size() / 2, sorted.end());
  const double median = sorted[sorted.size() / 2];
  const double darkest = *std::min_element(image.pixels.begin(), image.pixels.end());
  const double threshold = darkest + 0.25 * (median - darkest);
  Eigen::Vector2d sum = Eigen::Vector2d::Zero();
  double weight = 0;
  for (int y = 0; y < image.height; ++y) {
    for (int x = 0; x < image.width; ++x) {
      const double v = image.pixels[static_cast<size_t>(y * image.width + x)];
      if (v > threshold) continue;
      // Pixel centres at integer coordinates, as ct::View's P.
      sum += (threshold - v) * Eigen::Vector2d(x, y);
      weight += threshold - v;
    }
  }
  return sum / weight;
}

nlohmann::json GetJson(const net::Router& router, const std::string& target, int* status) {
  net::HttpRequest r;
  r.method = "GET";
  r.target = target;
  EXPECT_TRUE(net::ParseTarget(target, &r.path, &r.query));
  auto response = router.Handle(r);
  *status = response ? response->status : 0;
  return response && response->status == 200 ? nlohmann::json::parse(response->body)
                                             : nlohmann::json();
}

// GET /api/views/render.json at a non-preset angle and size: its P (world,
// through the registration) projects the bead's world position onto the
// bead's shadow in the render.jpg its "image" names, within a pixel.
TEST(RenderJson, PProjectsACtPointToWhereTheDrrShowsIt) {
  const core::RigidTransform ct_from_world =
      core::RigidTransform::FromQuaternion(Eigen::Quaterniond(0.9, 0.1, 0.2, -0.1), {5, -7, 3});
  CtViewOptions options;
  options.drr.collimator = false;
  // A fixed window: auto-windowing on a field that is nearly all air would
  // stretch noise. The bead's line integral is up to ~0.4.
  options.drr.auto_window = false;
  options.drr.window_low = 0.0;
  options.drr.window_high = 0.4;
  auto provider = CtViewProvider::Create(BeadVolume(), ct_from_world, options);
  ASSERT_TRUE(provider.ok()) << provider.error().message;
  net::Router router;
  RegisterViewRoutes(router, *provider);
  const Eigen::Vector3d bead_world = ct_from_world.Inverse() * Eigen::Vector3d(-16, 12, -4);
  for (const auto& [orbital, angular] : {std::pair{25.0, -15.0}, std::pair{-70.5, 20.0}}) {
    SCOPED_TRACE("orbital " + std::to_string(orbital) + " angular " + std::to_string(angular));
    int status = 0;
    const auto j = GetJson(router,
                           "/api/views/render.json?orbital=" + std::to_string(orbital) +
                               "&angular=" + std::to_string(angular) + "&width=200&height=160",
                           &status);
    ASSERT_EQ(status, 200);
    EXPECT_EQ(j["width"], 200);
    EXPECT_EQ(j["height"], 160);
    EXPECT_DOUBLE_EQ(j["angles"]["orbital"].get<double>(), orbital);
    core::Matrix34d P;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 4; ++c) P(r, c) = j["P"][r][c].get<double>();
    const Eigen::Vector2d expected = (P * bead_world.homogeneous()).hnormalized();

    net::HttpRequest image;
    image.method = "GET";
    image.target = j["image"].get<std::string>();
    ASSERT_TRUE(net::ParseTarget(image.target, &image.path, &image.query));
    const auto jpeg = router.Handle(image);
    ASSERT_TRUE(jpeg && jpeg->status == 200) << image.target;
    auto decoded = ct::DecodeJpeg(jpeg->body);
    ASSERT_TRUE(decoded.ok()) << decoded.error().message;
    ASSERT_EQ(decoded->width, 200);
    ASSERT_EQ(decoded->height, 160);
    EXPECT_THAT(DarkestSpot(*decoded), EigenNear(expected, 1.0));
  }
  int status = 0;
  GetJson(router, "/api/views/render.json?orbital=10&angular=95", &status);
  EXPECT_EQ(status, 422);  // parses, but the C-arm cannot take it
  GetJson(router, "/api/views/render.json?width=8", &status);
  EXPECT_EQ(status, 400);
  GetJson(router, "/api/views/render.json?height=12x", &status);
  EXPECT_EQ(status, 400);
  // Defaults: AP at the provider's size.
  const auto ap = GetJson(router, "/api/views/render.json", &status);
  ASSERT_EQ(status, 200);
  EXPECT_EQ(ap["width"], 512);
  EXPECT_EQ(ap["image"], "/api/views/render.jpg?orbital=0&angular=0&width=512&height=512");
}

// Previews (issue 18): a render.jpg up to preview_max_side a side is the DRR
// at ray pitch >= preview_ray_pitch_px; bigger images keep the DRR's own.
TEST(CtViewProvider, PreviewsCastCoarserRays) {
  CtViewOptions options = SmallOptions();
  options.drr.ray_pitch_px = 1;  // one ray per pixel unless a preview
  const ct::Volume volume = SmallVolume();
  auto provider = CtViewProvider::Create(volume, core::RigidTransform{}, options).value();
  const ct::CpuDrrRenderer renderer;
  const auto expected = [&](int side, int pitch) {
    const ct::View view = ct::MakeView(options.geometry, {"custom", "custom", 10, 5},
                                       provider->isocentre_mm(), side, side);
    ct::DrrOptions drr = options.drr;
    drr.ray_pitch_px = pitch;
    return ct::EncodeJpeg(renderer.Render(volume, view, drr), options.jpeg_quality).value();
  };
  const std::string preview = provider->RenderSizedJpeg({10, 5, 256, 256}).value();
  EXPECT_EQ(preview, expected(256, 2));
  EXPECT_NE(preview, expected(256, 1));
  EXPECT_EQ(provider->RenderSizedJpeg({10, 5, 300, 300}).value(), expected(300, 1));
}

// A CT finer than the previews' rays (0.5 mm; the rays of a 256^2 preview
// at pitch 2 are 1.6 mm apart at the isocentre) is previewed from its 3x3x3
// average; the release image still renders the CT itself.
TEST(CtViewProvider, PreviewsRenderACoarserCopyOfAFineCt) {
  const ct::Volume small = SmallVolume();
  // SmallVolume's voxels split into 4^3 (0.5 mm), same content.
  std::vector<float> hu(160 * 160 * 160);
  for (int k = 0; k < 160; ++k)
    for (int j = 0; j < 160; ++j)
      for (int i = 0; i < 160; ++i)
        hu[static_cast<size_t>(i + 160 * (j + 160 * k))] = small.At(i / 4, j / 4, k / 4);
  const ct::Volume fine({160, 160, 160}, {0.5, 0.5, 0.5}, Eigen::Matrix3d::Identity(),
                        {-40.75, -40.75, -40.75}, std::move(hu), "fine");
  CtViewOptions options = SmallOptions();
  options.isocentre_mm = Eigen::Vector3d::Zero();
  auto provider = CtViewProvider::Create(fine, core::RigidTransform{}, options).value();
  const ct::CpuDrrRenderer renderer;
  const auto expected = [&](const ct::Volume& volume, int side, int pitch) {
    const ct::View view = ct::MakeView(options.geometry, {"custom", "custom", 10, 5},
                                       Eigen::Vector3d::Zero(), side, side);
    ct::DrrOptions drr = options.drr;
    drr.ray_pitch_px = pitch;
    return ct::EncodeJpeg(renderer.Render(volume, view, drr), options.jpeg_quality).value();
  };
  const ct::Volume coarse = ct::DownsampleVolume(fine, {3, 3, 3});
  const std::string preview = provider->RenderSizedJpeg({10, 5, 256, 256}).value();
  EXPECT_EQ(preview, expected(coarse, 256, 2));
  EXPECT_NE(preview, expected(fine, 256, 2));
  EXPECT_EQ(provider->RenderSizedJpeg({10, 5, 300, 300}).value(),
            expected(fine, 300,
                     ct::RayPitchPx(fine,
                                    ct::MakeView(options.geometry, {"c", "c", 10, 5},
                                                 Eigen::Vector3d::Zero(), 300, 300),
                                    options.drr)));
  // Without preview_downsample, the preview is the fine CT's.
  options.preview_downsample = false;
  auto plain = CtViewProvider::Create(fine, core::RigidTransform{}, options).value();
  EXPECT_EQ(plain->RenderSizedJpeg({10, 5, 256, 256}).value(), expected(fine, 256, 2));
}

TEST(CtViewProvider, RejectsBadOptions) {
  CtViewOptions o = SmallOptions();
  o.width = 4;
  EXPECT_FALSE(CtViewProvider::Create(SmallVolume(), core::RigidTransform::Identity(), o).ok());
  o = SmallOptions();
  o.presets.clear();
  EXPECT_FALSE(CtViewProvider::Create(SmallVolume(), core::RigidTransform::Identity(), o).ok());
  o = SmallOptions();
  o.render_step_deg = 0;
  EXPECT_FALSE(CtViewProvider::Create(SmallVolume(), core::RigidTransform::Identity(), o).ok());
}

}  // namespace
}  // namespace station::server::views
