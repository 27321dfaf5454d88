// GET /api/tools: public, the tool in force with the spec's fields; the
// shaft from the file when it has one, else the thesis probe's as
// web/js/geometry.js PROBE draws it (tip to marker 1, 4 mm).
#include "server/setup/tool_routes.h"

#include <gtest/gtest.h>

#include <cmath>

namespace station::server::setup {
namespace {

using nlohmann::json;

json GetTools(const std::vector<core::ToolDefinition>& tools) {
  server::net::Router router;
  AddToolRoutes(router, [tools] { return tools; });
  server::net::HttpRequest request;
  request.method = "GET";
  request.path = request.target = "/api/tools";
  auto response = router.Handle(request);  // no Authorization: public
  STATION_CHECK(response && response->status == 200, "GET /api/tools");
  return json::parse(response->body);
}

TEST(ToolRoutes, ThesisProbeWithTheDefaultShaft) {
  const json tools = GetTools({core::ThesisProbe()});
  ASSERT_EQ(tools["tools"].size(), 1u);
  const json& t = tools["tools"][0];
  EXPECT_EQ(t["name"], "probe");
  ASSERT_EQ(t["markers"].size(), 4u);
  EXPECT_EQ(t["markers"][0]["id"], 1);
  EXPECT_EQ(t["markers"][0]["xyz"], json({0, 126.617, 16.553}));
  EXPECT_EQ(t["tip"], json({0, 0, 0}));
  // geometry.js PROBE: shaftEnd [0, 126.617, 16.553] from the tip, 4 mm.
  const double length = std::hypot(126.617, 16.553);
  EXPECT_NEAR(t["shaft"]["length_mm"].get<double>(), length, 1e-9);
  EXPECT_NEAR(t["shaft"]["axis"][0].get<double>(), 0.0, 1e-12);
  EXPECT_NEAR(t["shaft"]["axis"][1].get<double>(), 126.617 / length, 1e-12);
  EXPECT_NEAR(t["shaft"]["axis"][2].get<double>(), 16.553 / length, 1e-12);
  EXPECT_EQ(t["shaft"]["diameter_mm"], 4.0);
  EXPECT_EQ(t["material"], "steel");
}

TEST(ToolRoutes, ShaftAndMaterialFromTheToolFile) {
  core::ToolDefinition tool = core::ThesisProbe();
  tool.name = "hook";
  tool.tip_in_tool = Eigen::Vector3d(1, 2, 3);
  tool.shaft = core::ToolShaft{Eigen::Vector3d(0, 0, 1), 150.0, 3.5};
  tool.material = "titanium";
  const json tools = GetTools({tool});
  const json& t = tools["tools"][0];
  EXPECT_EQ(t["name"], "hook");
  EXPECT_EQ(t["tip"], json({1, 2, 3}));
  EXPECT_EQ(t["shaft"]["axis"], json({0, 0, 1}));
  EXPECT_EQ(t["shaft"]["length_mm"], 150.0);
  EXPECT_EQ(t["shaft"]["diameter_mm"], 3.5);
  EXPECT_EQ(t["material"], "titanium");
}

}  // namespace
}  // namespace station::server::setup

namespace station::server::setup {
namespace {

// A set: every tool in force, in order, each with its own shaft; tools may
// share marker ids (colour classes).
TEST(ToolRoutes, EveryToolOfASet) {
  core::ToolDefinition scope = core::DemoScope();
  const json tools = GetTools({core::ThesisProbe(), scope});
  ASSERT_EQ(tools["tools"].size(), 2u);
  EXPECT_EQ(tools["tools"][0]["name"], "probe");
  EXPECT_EQ(tools["tools"][1]["name"], "scope");
  EXPECT_EQ(tools["tools"][1]["markers"][0]["id"], 1);
  ASSERT_TRUE(scope.shaft.has_value());
  EXPECT_EQ(tools["tools"][1]["shaft"]["diameter_mm"], scope.shaft->diameter_mm);
  EXPECT_EQ(tools["tools"][1]["shaft"]["length_mm"], scope.shaft->length_mm);
}

// The reference tool says so (docs/interfaces.md); instruments have no role.
TEST(ToolRoutes, TheReferenceToolHasItsRole) {
  const json tools = GetTools({core::ThesisProbe(), core::DemoReference()});
  ASSERT_EQ(tools["tools"].size(), 2u);
  EXPECT_FALSE(tools["tools"][0].contains("role"));
  EXPECT_EQ(tools["tools"][1]["name"], "reference");
  EXPECT_EQ(tools["tools"][1]["role"], "reference");
}

}  // namespace
}  // namespace station::server::setup
