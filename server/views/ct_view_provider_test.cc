// Tests of the CT view provider: P through the registration, default
// placement of the CT in the workspace, rendering and its errors.
#include "server/views/ct_view_provider.h"

#include <gtest/gtest.h>

#include "ct/carm_geometry.h"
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
