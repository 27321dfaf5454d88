// The bundled demo files in data/demo/ agree with the synthetic rig they were
// written from (regenerate with build/.../write_demo_rig data/demo).
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>

#include "core/io/file_io.h"
#include "tests/support/matchers.h"
#include "tests/support/synthetic_rig.h"

namespace station {
namespace {

std::filesystem::path DemoDir() {
  const char* src = std::getenv("STATION_SOURCE_DIR");
  return std::filesystem::path(src ? src : ".") / "data" / "demo";
}

TEST(DemoData, CalibrationMatchesTheSyntheticRig) {
  auto cal = core::LoadCalibration(DemoDir() / "calibration.json");
  ASSERT_TRUE(cal.ok()) << cal.error().message;
  const auto rig = testing::MakeRig();
  ASSERT_EQ(cal->cameras.size(), rig.cameras.size());
  for (size_t i = 0; i < rig.cameras.size(); ++i) {
    EXPECT_EQ(cal->cameras[i].name(), rig.cameras[i].name());
    EXPECT_THAT(cal->cameras[i].ideal_projection(),
                testing::EigenNear(rig.cameras[i].ideal_projection(), 1e-6));
  }
}

// data/demo/tools.json (the demo's two tools, for --tool) is
// core::ThesisProbe() and core::DemoScope().
TEST(DemoData, ToolSetIsTheProbeAndTheScope) {
  auto set = core::LoadToolSet(DemoDir() / "tools.json");
  ASSERT_TRUE(set.ok()) << set.error().message;
  ASSERT_EQ(set->size(), 2u);
  const core::ToolDefinition scope = core::DemoScope();
  EXPECT_EQ((*set)[0].markers_in_tool, core::ThesisProbe().markers_in_tool);
  EXPECT_EQ((*set)[1].name, scope.name);
  EXPECT_EQ((*set)[1].markers_in_tool, scope.markers_in_tool);
  EXPECT_EQ((*set)[1].tip_in_tool, scope.tip_in_tool);
  ASSERT_TRUE((*set)[1].shaft.has_value());
  EXPECT_EQ((*set)[1].shaft->diameter_mm, scope.shaft->diameter_mm);
  EXPECT_EQ((*set)[1].shaft->length_mm, scope.shaft->length_mm);
}

TEST(DemoData, ToolAndFrameAreTheThesisValues) {
  auto tool = core::LoadTool(DemoDir() / "tool.json");
  ASSERT_TRUE(tool.ok()) << tool.error().message;
  EXPECT_EQ(tool->markers_in_tool.size(), 4u);
  EXPECT_THAT(tool->markers_in_tool.at(4),
              testing::EigenNear(Eigen::Vector3d(29.403, 262.097, 16.553), 1e-12));
  auto frame = core::LoadPointSet(DemoDir() / "frame.json");
  ASSERT_TRUE(frame.ok()) << frame.error().message;
  ASSERT_EQ(frame->points.size(), 12u);
  EXPECT_THAT(frame->points.at(10),
              testing::EigenNear(Eigen::Vector3d(119.1, -49.0, 98.37), 1e-12));
}

}  // namespace
}  // namespace station
