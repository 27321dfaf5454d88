// Tests of fluoroscopy shots: the tools taken from the latest poses, and
// GET /api/views/shot.jpg showing the tool as metal where P projects it.
#include "server/views/shot_tools.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include "ct/jpeg.h"
#include "server/net/http_types.h"
#include "server/net/router.h"
#include "server/views/ct_view_provider.h"
#include "tests/support/matchers.h"

namespace station::server::views {
namespace {

using station::testing::EigenNear;

core::ToolDefinition Pointer() {
  core::ToolDefinition tool;
  tool.name = "pointer";
  tool.shaft = core::ToolShaft{Eigen::Vector3d(0, 2, 0), 60.0, 3.0};  // axis not unit on purpose
  tool.material = "titanium";
  return tool;
}

core::PoseMessage PoseOf(const std::string& tool, const Eigen::Vector3d& tip,
                         const Eigen::Quaterniond& rotation, bool visible = true) {
  core::PoseMessage pose;
  pose.tool = tool;
  pose.visible = visible;
  pose.tip = tip;
  pose.rotation = rotation;
  return pose;
}

TEST(ShotToolAt, RotatesTheShaftIntoTheWorld) {
  const Eigen::Quaterniond q(Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitZ()));
  const auto shot = ShotToolAt(Pointer(), PoseOf("pointer", {1, 2, 3}, q));
  ASSERT_TRUE(shot.has_value());
  EXPECT_THAT(shot->tip, EigenNear(Eigen::Vector3d(1, 2, 3), 1e-12));
  EXPECT_THAT(shot->axis, EigenNear(Eigen::Vector3d(-1, 0, 0), 1e-12));  // +y turned 90 deg about z
  EXPECT_EQ(shot->length_mm, 60.0);
  EXPECT_EQ(shot->diameter_mm, 3.0);
  EXPECT_EQ(shot->material, "titanium");
  EXPECT_FALSE(ShotToolAt(Pointer(), PoseOf("pointer", {1, 2, 3}, q, false)).has_value());
  core::ToolDefinition no_shaft = Pointer();
  no_shaft.shaft.reset();
  EXPECT_FALSE(ShotToolAt(no_shaft, PoseOf("pointer", {1, 2, 3}, q)).has_value());
}

TEST(LatestToolPoses, ShowsToolsSeenLatelyAtTheirLastPose) {
  LatestToolPoses seen(/*max_age_us=*/500'000);
  core::ToolDefinition scope = Pointer();
  scope.name = "scope";
  const std::vector<core::ToolDefinition> tools = {Pointer(), scope};
  const Eigen::Quaterniond id = Eigen::Quaterniond::Identity();
  EXPECT_TRUE(seen.ShotTools(tools, 0).empty());
  seen.Observe(PoseOf("pointer", {1, 0, 0}, id), 1'000'000);
  seen.Observe(PoseOf("pointer", {2, 0, 0}, id), 1'100'000);
  seen.Observe(PoseOf("scope", {5, 0, 0}, id), 1'100'000);
  seen.Observe(PoseOf("stranger", {9, 0, 0}, id), 1'100'000);  // not a tool in force
  auto now = seen.ShotTools(tools, 1'200'000);
  ASSERT_EQ(now.size(), 2u);
  EXPECT_EQ(now[0].name, "pointer");
  EXPECT_EQ(now[0].tip.x(), 2.0);
  EXPECT_EQ(now[1].name, "scope");
  // A refused instant keeps the scope where it was last seen; then the
  // pointer, and later the scope, go stale.
  seen.Observe(PoseOf("scope", {7, 0, 0}, id, false), 1'300'000);
  seen.Observe(PoseOf("scope", {6, 0, 0}, id), 1'200'000);
  now = seen.ShotTools(tools, 1'650'000);
  ASSERT_EQ(now.size(), 1u);
  EXPECT_EQ(now[0].name, "scope");
  EXPECT_EQ(now[0].tip.x(), 6.0);
  EXPECT_TRUE(seen.ShotTools(tools, 1'750'000).empty());
}

// A 64 mm water cube (2 mm voxels) in air.
ct::Volume WaterCube() {
  std::vector<float> hu(40 * 40 * 40, -1000.0f);
  for (int k = 4; k < 36; ++k)
    for (int j = 4; j < 36; ++j)
      for (int i = 4; i < 36; ++i) hu[static_cast<size_t>(i + 40 * (j + 40 * k))] = 0.0f;
  return ct::Volume({40, 40, 40}, {2, 2, 2}, Eigen::Matrix3d::Identity(), {-39, -39, -39}, hu,
                    "test");
}

ct::Image8 GetJpeg(const net::Router& router, const std::string& target, int* status) {
  net::HttpRequest r;
  r.method = "GET";
  r.target = target;
  EXPECT_TRUE(net::ParseTarget(r.target, &r.path, &r.query));
  const auto response = router.Handle(r);
  *status = response ? response->status : 0;
  if (!response || response->status != 200) return {};
  auto image = ct::DecodeJpeg(response->body);
  EXPECT_TRUE(image.ok());
  return image.ok() ? *image : ct::Image8{};
}

TEST(ShotRoute, ShowsTheToolAsMetalWherePProjectsIt) {
  const core::RigidTransform ct_from_world =
      core::RigidTransform::FromQuaternion(Eigen::Quaterniond(0.9, 0.1, 0.2, -0.1), {5, -7, 3});
  CtViewOptions options;
  options.width = 128;
  options.height = 128;
  options.isocentre_mm = Eigen::Vector3d::Zero();
  // A fixed window: the auto window of a field mostly air would put the
  // 64 mm of water at black already. Water reads ~1.3, the shaft adds ~2.9.
  options.drr.auto_window = false;
  options.drr.window_low = 0.0;
  options.drr.window_high = 4.0;
  auto provider = CtViewProvider::Create(WaterCube(), ct_from_world, options);
  ASSERT_TRUE(provider.ok()) << provider.error().message;
  // A steel shaft across the cube in CT x, given in the world.
  const core::RigidTransform world_from_ct = ct_from_world.Inverse();
  ShotTool tool{"pointer",
                world_from_ct * Eigen::Vector3d(-20, 0, 0),
                world_from_ct.rotation * Eigen::Vector3d::UnitX(),
                40.0,
                3.0,
                "steel"};
  std::vector<ShotTool> tools = {tool};
  net::Router router;
  RegisterShotRoute(router, *provider, [&tools] { return tools; });

  auto plain = (*provider)->ViewImageJpeg("ap");
  ASSERT_TRUE(plain.ok());
  const ct::Image8 before = *ct::DecodeJpeg(*plain);
  const int64_t integral_renders = (*provider)->integral_renders();
  int status = 0;
  const ct::Image8 shot = GetJpeg(router, "/api/views/shot.jpg?view=ap", &status);
  ASSERT_EQ(status, 200);
  EXPECT_EQ((*provider)->integral_renders(), integral_renders);  // the kept integrals
  const core::Matrix34d P = (*provider)->Views().front().P;      // ap, world -> pixels
  int along = 0, dark = 0;
  for (double s = 5; s <= 35; s += 1) {
    const Eigen::Vector2d px = (P * (tool.tip + s * tool.axis).homogeneous()).hnormalized();
    const int u = static_cast<int>(std::lround(px.x())), v = static_cast<int>(std::lround(px.y()));
    ++along;
    dark += shot.at(u, v) + 60 < before.at(u, v) ? 1 : 0;
  }
  EXPECT_EQ(dark, along);
  // Away from the tool the shot is the plain image (JPEG noise aside).
  int far = 0, same = 0;
  for (int v = 0; v < 128; v += 4) {
    for (int u = 0; u < 128; u += 4) {
      const Eigen::Vector2d tip_px = (P * tool.tip.homogeneous()).hnormalized();
      if (std::abs(v - tip_px.y()) < 12) continue;  // the shaft's rows at AP
      ++far;
      same += std::abs(shot.at(u, v) - before.at(u, v)) <= 8 ? 1 : 0;
    }
  }
  EXPECT_EQ(same, far);

  // Any angle, as render.jpg takes it; without tools it is the plain image.
  const ct::Image8 lao = GetJpeg(router, "/api/views/shot.jpg?orbital=30&angular=5", &status);
  EXPECT_EQ(status, 200);
  EXPECT_EQ(lao.width, 128);
  tools.clear();
  const ct::Image8 empty = GetJpeg(router, "/api/views/shot.jpg?view=ap", &status);
  ASSERT_EQ(status, 200);
  EXPECT_EQ(empty.pixels, before.pixels);

  GetJpeg(router, "/api/views/shot.jpg?view=nope", &status);
  EXPECT_EQ(status, 404);
  GetJpeg(router, "/api/views/shot.jpg?orbital=abc", &status);
  EXPECT_EQ(status, 400);
  GetJpeg(router, "/api/views/shot.jpg?angular=95", &status);
  EXPECT_EQ(status, 422);
  tools = {tool};
  tools[0].material = "gold";
  GetJpeg(router, "/api/views/shot.jpg?view=ap", &status);
  EXPECT_EQ(status, 422);  // names the material it does not know
}

TEST(CtViewProvider, KeepsLineIntegralsWithinItsBudget) {
  CtViewOptions options;
  options.width = 64;
  options.height = 64;
  options.integral_cache_bytes = 2 * 64 * 64 * 5;  // two views with their images
  auto provider = CtViewProvider::Create(WaterCube(), core::RigidTransform::Identity(), options);
  ASSERT_TRUE(provider.ok()) << provider.error().message;
  const CtViewProvider& p = **provider;
  for (const double orbital : {10.0, 20.0, 30.0}) ASSERT_TRUE(p.RenderJpeg(orbital, 0).ok());
  EXPECT_EQ(p.integral_renders(), 3);
  // The last two are kept: their shots render nothing; the first was let go.
  ShotRequest shot;
  for (const double orbital : {30.0, 20.0}) {
    shot.render = {orbital, 0, 0, 0};
    ASSERT_TRUE(p.ShotJpeg(shot, {}).ok());
  }
  EXPECT_EQ(p.integral_renders(), 3);
  shot.render = {10.0, 0, 0, 0};
  ASSERT_TRUE(p.ShotJpeg(shot, {}).ok());
  EXPECT_EQ(p.integral_renders(), 4);
}

}  // namespace
}  // namespace station::server::views
