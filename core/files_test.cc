// Tests of the file codecs: round trips and errors that name field and line.
#include "core/files.h"

#include <gtest/gtest.h>

#include "tests/support/matchers.h"
#include "tests/support/synthetic_rig.h"

namespace station::core {
namespace {

using station::testing::EigenNear;
using ::testing::HasSubstr;

TEST(Calibration, RoundTripModelAndDltCameras) {
  auto rig = station::testing::MakeRig({.num_cameras = 2});
  Calibration cal = station::testing::RigCalibration(rig);
  cal.cameras.push_back(
      Camera::FromProjection("dlt", 1920, 1080, rig.cameras[0].ideal_projection(), 0.8));
  auto back = ParseCalibration(EncodeCalibration(cal), "cal.json");
  ASSERT_TRUE(back.ok()) << back.error().message;
  ASSERT_EQ(back->cameras.size(), 3u);
  for (size_t i = 0; i < 3; ++i) {
    EXPECT_EQ(back->cameras[i].name(), cal.cameras[i].name());
    EXPECT_THAT(back->cameras[i].ideal_projection(),
                EigenNear(cal.cameras[i].ideal_projection(), 1e-6));
  }
  EXPECT_TRUE(back->cameras[0].has_model());
  EXPECT_FALSE(back->cameras[2].has_model());
  EXPECT_DOUBLE_EQ(back->cameras[2].rms_px(), 0.8);
  EXPECT_EQ(back->Find("right"), &back->cameras[1]);
  EXPECT_EQ(back->Find("nope"), nullptr);
}

TEST(Calibration, ErrorsNameFieldAndLine) {
  const std::string text = R"({"units":"mm","cameras":[
  {"name":"left","width":1920,"height":1080,
   "K":[[1000,0,960],[0,1000,540],[0,0,1]],"dist":[0,0,0,0,0],
   "R":[[1,0,0],[0,1,0],[0,0,1]],"t":[0,0,0]},
  {"name":"right","width":1920,"height":1080,
   "K":[[1000,0,960],[0,1000],[0,0,1]],
   "R":[[1,0,0],[0,1,0],[0,0,1]],"t":[0,0,0]}]})";
  auto r = ParseCalibration(text, "calibration.json");
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.error().message, HasSubstr("calibration.json:6"));
  EXPECT_THAT(r.error().message, HasSubstr("cameras[1].K"));
}

TEST(Calibration, RejectsMalformedJsonWithLineAndColumn) {
  auto r = ParseCalibration("{\"cameras\": [\n  {\"name\": \"a\",,}\n]}", "c.json");
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.error().message, HasSubstr("c.json:2:"));
  EXPECT_THAT(r.error().message, HasSubstr("malformed JSON"));
}

TEST(Calibration, RejectsDuplicateNamesAndNonRotations) {
  const std::string cam =
      R"({"name":"a","width":10,"height":10,"K":[[1,0,5],[0,1,5],[0,0,1]],"R":[[1,0,0],[0,1,0],[0,0,1]],"t":[0,0,0]})";
  auto dup = ParseCalibration("{\"cameras\":[" + cam + "," + cam + "]}", "c.json");
  ASSERT_FALSE(dup.ok());
  EXPECT_THAT(dup.error().message, HasSubstr("duplicate camera name"));
  std::string bad = cam;
  bad.replace(bad.find("[[1,0,0],[0,1,0]"), 16, "[[2,0,0],[0,1,0]");
  auto rot = ParseCalibration("{\"cameras\":[" + bad + "]}", "c.json");
  ASSERT_FALSE(rot.ok());
  EXPECT_THAT(rot.error().message, HasSubstr("cameras[0].R"));
}

TEST(Tool, RoundTripAndValidation) {
  auto back = ParseTool(EncodeTool(ThesisProbe()), "tool.json");
  ASSERT_TRUE(back.ok());
  EXPECT_EQ(back->markers_in_tool.size(), 4u);
  EXPECT_THAT(back->markers_in_tool.at(3),
              EigenNear(Eigen::Vector3d(-29.88, 226.424, 16.553), 1e-12));
  auto dup = ParseTool(
      R"({"name":"p","markers":[{"id":1,"xyz":[0,0,0]},{"id":1,"xyz":[1,0,0]},{"id":2,"xyz":[0,1,0]}],"tip":[0,0,0]})",
      "t.json");
  ASSERT_FALSE(dup.ok());
  EXPECT_THAT(dup.error().message, HasSubstr("markers[1].id"));
  auto line = ParseTool(
      R"({"name":"p","markers":[{"id":1,"xyz":[0,0,0]},{"id":2,"xyz":[1,0,0]},{"id":3,"xyz":[2,0,0]}],"tip":[0,0,0]})",
      "t.json");
  ASSERT_FALSE(line.ok());
  EXPECT_THAT(line.error().message, HasSubstr("collinear"));
}

// The optional shaft and material (spec section 6) round-trip; a tool
// without them has none; a zero axis or a negative length is refused.
TEST(Tool, OptionalShaftAndMaterial) {
  ToolDefinition probe = ThesisProbe();
  EXPECT_FALSE(ParseTool(EncodeTool(probe), "tool.json")->shaft.has_value());
  probe.shaft = ToolShaft{Eigen::Vector3d(0, 2, 0), 120.0, 4.0};
  probe.material = "steel";
  auto back = ParseTool(EncodeTool(probe), "tool.json");
  ASSERT_TRUE(back.ok()) << back.error().message;
  ASSERT_TRUE(back->shaft.has_value());
  EXPECT_THAT(back->shaft->axis, EigenNear(Eigen::Vector3d(0, 1, 0), 1e-12));
  EXPECT_DOUBLE_EQ(back->shaft->length_mm, 120.0);
  EXPECT_DOUBLE_EQ(back->shaft->diameter_mm, 4.0);
  EXPECT_EQ(back->material, "steel");
  const std::string markers =
      R"("markers":[{"id":1,"xyz":[0,0,0]},{"id":2,"xyz":[1,0,0]},{"id":3,"xyz":[0,1,0]}],"tip":[0,0,0])";
  auto zero = ParseTool(
      R"({"name":"p",)" + markers + R"(,"shaft":{"axis":[0,0,0],"length_mm":1,"diameter_mm":1}})",
      "t.json");
  ASSERT_FALSE(zero.ok());
  EXPECT_THAT(zero.error().message, HasSubstr("shaft.axis"));
  auto negative = ParseTool(
      R"({"name":"p",)" + markers + R"(,"shaft":{"axis":[0,0,1],"length_mm":-1,"diameter_mm":1}})",
      "t.json");
  ASSERT_FALSE(negative.ok());
  EXPECT_THAT(negative.error().message, HasSubstr("shaft.length_mm"));
}

// A set of tools (spec section 6) round-trips with each tool's options; a
// single-tool file is a set of one and one tool is written in that form;
// tools may share marker ids but not names; a bad field names its tool.
TEST(ToolSet, RoundTripSingleFormAndValidation) {
  ToolDefinition probe = ThesisProbe();
  ToolDefinition scope = ThesisProbe();
  scope.name = "scope";
  scope.tip_in_tool = Eigen::Vector3d(1, -150, 2);
  scope.shaft = ToolShaft{Eigen::Vector3d(0, 0, 3), 180.0, 4.0};
  scope.material = "titanium";
  auto back = ParseToolSet(EncodeToolSet({probe, scope}), "tools.json");
  ASSERT_TRUE(back.ok()) << back.error().message;
  ASSERT_EQ(back->size(), 2u);
  EXPECT_EQ((*back)[0].name, "probe");
  EXPECT_FALSE((*back)[0].shaft.has_value());
  EXPECT_EQ((*back)[1].name, "scope");
  EXPECT_EQ((*back)[1].markers_in_tool.size(), 4u);  // the same ids as the probe's
  EXPECT_THAT((*back)[1].tip_in_tool, EigenNear(Eigen::Vector3d(1, -150, 2), 1e-12));
  ASSERT_TRUE((*back)[1].shaft.has_value());
  EXPECT_THAT((*back)[1].shaft->axis, EigenNear(Eigen::Vector3d(0, 0, 1), 1e-12));
  EXPECT_EQ((*back)[1].material, "titanium");

  const std::string single = EncodeToolSet({probe});
  EXPECT_EQ(single, EncodeTool(probe));
  auto one = ParseToolSet(single, "tool.json");
  ASSERT_TRUE(one.ok()) << one.error().message;
  ASSERT_EQ(one->size(), 1u);
  EXPECT_THAT(one->front().markers_in_tool.at(3),
              EigenNear(Eigen::Vector3d(-29.88, 226.424, 16.553), 1e-12));

  const std::string tool =
      R"({"name":"p","markers":[{"id":1,"xyz":[0,0,0]},{"id":2,"xyz":[1,0,0]},{"id":3,"xyz":[0,1,0]}],"tip":[0,0,0]})";
  auto dup = ParseToolSet(R"({"tools":[)" + tool + "," + tool + "]}", "t.json");
  ASSERT_FALSE(dup.ok());
  EXPECT_THAT(dup.error().message, HasSubstr("tools[1].name"));
  EXPECT_THAT(dup.error().message, HasSubstr("duplicate tool name"));
  std::string bad_shaft = tool;
  bad_shaft.insert(bad_shaft.size() - 1,
                   R"(,"shaft":{"axis":[0,0,0],"length_mm":1,"diameter_mm":1})");
  auto shaft = ParseToolSet(R"({"tools":[)" + bad_shaft + "]}", "t.json");
  ASSERT_FALSE(shaft.ok());
  EXPECT_THAT(shaft.error().message, HasSubstr("tools[0].shaft.axis"));
  auto empty = ParseToolSet(R"({"tools":[]})", "t.json");
  ASSERT_FALSE(empty.ok());
  EXPECT_THAT(empty.error().message, HasSubstr("1 to 16 tools"));
  auto not_object = ParseToolSet(R"({"tools":[3]})", "t.json");
  ASSERT_FALSE(not_object.ok());
  EXPECT_THAT(not_object.error().message, HasSubstr("tools[0]"));
}

TEST(ToolSet, ReferenceRole) {
  auto back = ParseToolSet(EncodeToolSet({ThesisProbe(), DemoReference()}), "tools.json");
  ASSERT_TRUE(back.ok()) << back.error().message;
  EXPECT_FALSE(back->at(0).is_reference());
  EXPECT_TRUE(back->at(1).is_reference());
  EXPECT_EQ(back->at(1).role, "reference");
  // No role in the file: an instrument, and none written back.
  EXPECT_EQ(EncodeTool(ThesisProbe()).find("role"), std::string::npos);

  const std::string tool =
      R"({"name":"p","markers":[{"id":1,"xyz":[0,0,0]},{"id":2,"xyz":[1,0,0]},{"id":3,"xyz":[0,1,0]}],"tip":[0,0,0])";
  auto instrument = ParseTool(tool + R"(,"role":"instrument"})", "t.json");
  ASSERT_TRUE(instrument.ok()) << instrument.error().message;
  EXPECT_TRUE(instrument->role.empty());
  auto unknown = ParseTool(tool + R"(,"role":"drf"})", "t.json");
  ASSERT_FALSE(unknown.ok());
  EXPECT_THAT(unknown.error().message, HasSubstr("role"));
  const std::string ref = tool + R"(,"role":"reference"})";
  std::string ref2 = ref;
  ref2.replace(ref2.find(R"("p")"), 3, R"("q")");
  auto two = ParseToolSet(R"({"tools":[)" + ref + "," + ref2 + "]}", "t.json");
  ASSERT_FALSE(two.ok());
  EXPECT_THAT(two.error().message, HasSubstr("tools[1].role"));
  EXPECT_THAT(two.error().message, HasSubstr("only one tool may be the reference"));
}

TEST(PointFiles, RoundTripsAndRangeChecks) {
  auto frame = ParsePointSet(EncodePointSet(station::testing::ThesisFrame()), "frame.json");
  ASSERT_TRUE(frame.ok());
  EXPECT_EQ(frame->points.size(), 12u);
  PointObservations obs{"left", 640, 480, {{1, {10.5, 20.25}}, {7, {639.4, 0}}}};
  auto back = ParsePointObservations(EncodePointObservations(obs), "l.obs.json");
  ASSERT_TRUE(back.ok());
  EXPECT_THAT(back->points.at(7), EigenNear(Eigen::Vector2d(639.4, 0), 1e-12));
  auto outside = ParsePointObservations(
      R"({"camera":"l","width":640,"height":480,"points":[{"id":1,"u":700,"v":3}]})", "o.json");
  ASSERT_FALSE(outside.ok());
  EXPECT_THAT(outside.error().message, HasSubstr("outside"));
  auto missing = ParsePointSet(R"({"points":[{"id":1}]})", "p.json");
  ASSERT_FALSE(missing.ok());
  EXPECT_THAT(missing.error().message, HasSubstr("points[0].xyz: missing required field"));
}

TEST(Registration, RoundTrip) {
  Registration reg;
  reg.ct_from_world = RigidTransform::FromQuaternion(Eigen::Quaterniond(1, 0.2, 0, 0), {1, 2, 3});
  reg.fre_mm = 0.42;
  reg.points.push_back({1, {1, 2, 3}, {4, 5, 6}, 0.3});
  auto back = ParseRegistration(EncodeRegistration(reg), "r.json");
  ASSERT_TRUE(back.ok()) << back.error().message;
  EXPECT_THAT(back->ct_from_world.rotation, EigenNear(reg.ct_from_world.rotation, 1e-12));
  EXPECT_DOUBLE_EQ(back->fre_mm, 0.42);
  ASSERT_EQ(back->points.size(), 1u);
  EXPECT_DOUBLE_EQ(back->points[0].error_mm, 0.3);
  EXPECT_FALSE(back->ct_from_reference.has_value());

  // Solved relative to a reference tool: the anchor comes back too.
  reg.ct_from_reference =
      RigidTransform::FromQuaternion(Eigen::Quaterniond(0.9, 0, 0.3, 0.1), {-5, 7, 11});
  auto anchored = ParseRegistration(EncodeRegistration(reg), "r.json");
  ASSERT_TRUE(anchored.ok()) << anchored.error().message;
  ASSERT_TRUE(anchored->ct_from_reference.has_value());
  EXPECT_THAT(anchored->ct_from_reference->rotation,
              EigenNear(reg.ct_from_reference->rotation, 1e-12));
  EXPECT_THAT(anchored->ct_from_reference->translation,
              EigenNear(Eigen::Vector3d(-5, 7, 11), 1e-12));
  auto not_rotation =
      ParseRegistration(R"({"ct_from_world":{"R":[[1,0,0],[0,1,0],[0,0,1]],"t":[0,0,0]},)"
                        R"("ct_from_reference":{"R":[[2,0,0],[0,1,0],[0,0,1]],"t":[0,0,0]}})",
                        "r.json");
  ASSERT_FALSE(not_rotation.ok());
  EXPECT_THAT(not_rotation.error().message, HasSubstr("ct_from_reference"));
}

// Recordings: frames kept in order; blank lines and the other agent
// messages an agent's recording may hold skipped; a bad line named.
TEST(FrameRecording, KeepsFramesSkipsOtherMessagesAndNamesBadLines) {
  FrameMessage a;
  a.camera = "left";
  a.seq = 1;
  a.t_us = 1000;
  a.markers = {{1, 10.5, 20.25, 30.0}};
  FrameMessage b = a;
  b.camera = "right";
  b.seq = 2;
  b.markers.clear();
  HelloMessage hello;
  hello.camera = "left";
  hello.width = 1920;
  hello.height = 1080;
  const std::string text = Encode(hello) + "\n" + Encode(a) + "\n\n  \r\n" + Encode(b) + "\r\n" +
                           Encode(PongMessage{5, 6});
  auto frames = ParseFrameRecording(text, "rec.jsonl");
  ASSERT_TRUE(frames.ok()) << frames.error().message;
  ASSERT_EQ(frames->size(), 2u);
  EXPECT_EQ((*frames)[0].camera, "left");
  EXPECT_EQ((*frames)[0].t_us, 1000);
  ASSERT_EQ((*frames)[0].markers.size(), 1u);
  EXPECT_DOUBLE_EQ((*frames)[0].markers[0].v, 20.25);
  EXPECT_EQ((*frames)[1].camera, "right");
  EXPECT_TRUE((*frames)[1].markers.empty());

  auto empty = ParseFrameRecording("", "rec.jsonl");
  ASSERT_TRUE(empty.ok());
  EXPECT_TRUE(empty->empty());

  auto truncated =
      ParseFrameRecording(Encode(a) + "\n" + R"({"type":"frame","camera":"left"})", "rec.jsonl");
  ASSERT_FALSE(truncated.ok());
  EXPECT_THAT(truncated.error().message, HasSubstr("rec.jsonl:2: "));
  auto garbage = ParseFrameRecording("\n\nnot json\n", "rec.jsonl");
  ASSERT_FALSE(garbage.ok());
  EXPECT_THAT(garbage.error().message, HasSubstr("rec.jsonl:3: "));
  auto unknown = ParseFrameRecording(R"({"type":"pose"})", "rec.jsonl");
  ASSERT_FALSE(unknown.ok());
  EXPECT_THAT(unknown.error().message, HasSubstr("rec.jsonl:1: "));
}

}  // namespace
}  // namespace station::core
