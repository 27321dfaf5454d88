// Slicer markups and ITK transform files: round trips, both coordinate
// systems, Slicer's own file layouts, and the transform as Slicer reads it.
#include "server/registration/slicer_files.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <Eigen/Geometry>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>

#include "server/registration/registration_service.h"

namespace station::server::registration {
namespace {

std::vector<MarkupPoint> SomePoints() {
  return {{"F-1", {12.5, -40.25, 101.0}}, {"F-2", {-3, 7, -9.75}}, {"femoral head", {1, 2, 3}}};
}

TEST(MarkupsJson, RoundTripsInLps) {
  const auto points = SomePoints();
  const std::string text = EncodeMarkupsJson(points, "fiducials");
  const auto j = nlohmann::json::parse(text);
  EXPECT_EQ(j["markups"][0]["coordinateSystem"], "LPS");
  EXPECT_EQ(j["markups"][0]["type"], "Fiducial");
  auto back = ParseMarkupsJson(text, "f.mrk.json");
  ASSERT_TRUE(back.ok()) << back.error().message;
  ASSERT_EQ(back->size(), points.size());
  for (size_t i = 0; i < points.size(); ++i) {
    EXPECT_EQ((*back)[i].label, points[i].label);
    EXPECT_EQ((*back)[i].lps, points[i].lps);
  }
}

TEST(MarkupsJson, ReadsRasAsSlicerWritesIt) {
  // As Slicer saves a point list in RAS: x and y of LPS negated.
  const std::string text = R"({"@schema":"...","markups":[{"type":"Fiducial",
    "coordinateSystem":"RAS","controlPoints":[{"id":"1","label":"F-7","position":[-10.0,20.0,30.0]}]}]})";
  auto points = ParseMarkupsJson(text, "ras.mrk.json");
  ASSERT_TRUE(points.ok()) << points.error().message;
  ASSERT_EQ(points->size(), 1u);
  EXPECT_EQ((*points)[0].lps, Eigen::Vector3d(10.0, -20.0, 30.0));
  EXPECT_EQ((*points)[0].label, "F-7");
}

TEST(MarkupsJson, RejectsWhatIsNotAPointList) {
  EXPECT_FALSE(ParseMarkupsJson("nope", "a").ok());
  EXPECT_FALSE(ParseMarkupsJson(R"({"markups":[]})", "a").ok());
  EXPECT_FALSE(
      ParseMarkupsJson(
          R"({"markups":[{"coordinateSystem":"XYZ","controlPoints":[{"position":[1,2,3]}]}]})", "a")
          .ok());
  auto bad = ParseMarkupsJson(R"({"markups":[{"controlPoints":[{"position":[1,"x",3]}]}]})", "b");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.error().message.find("controlPoints[0].position"), std::string::npos);
}

TEST(Fcsv, RoundTripsAndReadsOlderRasFiles) {
  const auto points = SomePoints();
  auto back = ParseFcsv(EncodeFcsv(points), "f.fcsv");
  ASSERT_TRUE(back.ok()) << back.error().message;
  ASSERT_EQ(back->size(), points.size());
  for (size_t i = 0; i < points.size(); ++i) {
    EXPECT_EQ((*back)[i].lps, points[i].lps);
    EXPECT_EQ((*back)[i].label, points[i].label);
  }
  // Slicer 4.10 style: no system line (RAS), the 4.x column list.
  const std::string old =
      "# Markups fiducial file version = 4.10\n"
      "# columns = id,x,y,z,ow,ox,oy,oz,vis,sel,lock,label,desc,associatedNodeID\n"
      "vtkMRMLMarkupsFiducialNode_0,-1.5,2.5,3,0,0,0,1,1,1,0,F-4,,vtkMRMLScalarVolumeNode1\n";
  auto ras = ParseFcsv(old, "old.fcsv");
  ASSERT_TRUE(ras.ok()) << ras.error().message;
  EXPECT_EQ((*ras)[0].lps, Eigen::Vector3d(1.5, -2.5, 3));
  // "# CoordinateSystem = 1" is LPS.
  auto lps = ParseFcsv("# CoordinateSystem = 1\n1,4,5,6,0,0,0,1,1,1,0,\"a, b\",,\n", "lps.fcsv");
  ASSERT_TRUE(lps.ok()) << lps.error().message;
  EXPECT_EQ((*lps)[0].lps, Eigen::Vector3d(4, 5, 6));
  EXPECT_EQ((*lps)[0].label, "a, b");
  auto bad = ParseFcsv("1,4,five,6\n", "bad.fcsv");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.error().message.find("bad.fcsv:1"), std::string::npos);
}

TEST(FiducialIds, ComeFromTheLabels) {
  auto ids = FiducialIds(SomePoints(), "x");
  ASSERT_TRUE(ids.ok());
  EXPECT_EQ(*ids, (std::vector<int>{1, 2, 3}));
  std::vector<MarkupPoint> clash = {{"F-2", {}}, {"B2", {}}};
  EXPECT_FALSE(FiducialIds(clash, "x").ok());
}

// Slicer's reading of an ITK .tfm (vtkITKTransformConverter): the file is
// the LPS resampling transform (parent to child); the node's to-parent
// matrix in RAS is inverse(RAS_from_LPS * M * LPS_from_RAS). Written here
// from that rule, independently of EncodeItkTfm.
Eigen::Matrix4d SlicerToParent(const std::string& tfm) {
  const auto at = tfm.find("Parameters:");
  std::istringstream in(tfm.substr(at + 11));
  std::vector<double> p(12);
  for (double& v : p) in >> v;
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) m(r, c) = p[static_cast<size_t>(3 * r + c)];
    m(r, 3) = p[static_cast<size_t>(9 + r)];
  }
  const Eigen::Matrix4d flip = Eigen::Vector4d(-1, -1, 1, 1).asDiagonal();
  return (flip * m * flip).inverse();
}

TEST(ItkTfm, SlicerPlacesTheTrackerOnTheCtInRas) {
  std::mt19937 rng(4);
  for (int trial = 0; trial < 20; ++trial) {
    const core::RigidTransform ct_from_world{
        Eigen::Quaterniond::UnitRandom().toRotationMatrix(),
        Eigen::Vector3d(std::uniform_real_distribution<double>(-300, 300)(rng), 25.0, -140.0)};
    const std::string tfm = EncodeItkTfm(ct_from_world);
    EXPECT_EQ(tfm.rfind("#Insight Transform File V1.0\n", 0), 0u);
    // A world point goes to the CT point it registers to, shown in RAS.
    const Eigen::Vector3d world(31.0, -7.5, 402.0);
    const Eigen::Vector3d lps = ct_from_world * world;
    const Eigen::Vector3d ras = (SlicerToParent(tfm) * world.homogeneous()).hnormalized();
    EXPECT_LT((ras - Eigen::Vector3d(-lps.x(), -lps.y(), lps.z())).norm(), 1e-9)
        << "trial " << trial;
    // And the file reads back to the same registration.
    auto back = ParseItkTfm(tfm, "t.tfm");
    ASSERT_TRUE(back.ok()) << back.error().message;
    EXPECT_LT((back->rotation - ct_from_world.rotation).norm(), 1e-12);
    EXPECT_LT((back->translation - ct_from_world.translation).norm(), 1e-9);
  }
}

TEST(ItkTfm, RejectsOtherTransforms) {
  EXPECT_FALSE(ParseItkTfm("Transform: BSplineTransform_double_3_3\nParameters: 1\n", "a").ok());
  EXPECT_FALSE(ParseItkTfm("Transform: AffineTransform_double_3_3\nParameters: 2 0 0 0 2 0 0 0 "
                           "2 0 0 0\nFixedParameters: 0 0 0\n",
                           "scaled")
                   .ok());
}

TEST(FindFiducials, ReadsSlicerMarkupsGivenOnTheCommandLine) {
  const auto dir =
      std::filesystem::temp_directory_path() / ("slicer-files-test-" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const auto fiducials = dir / "beads.fcsv";
  std::ofstream(fiducials) << "# CoordinateSystem = RAS\n1,-10,-20,30,0,0,0,1,1,1,0,F-5,,\n"
                              "2,1,2,3,0,0,0,1,1,1,0,F-6,,\n";
  auto list = FindFiducials(fiducials.string(), "");
  ASSERT_TRUE(list.ok()) << list.error().message;
  ASSERT_EQ(list->fiducials.size(), 2u);
  EXPECT_EQ(list->fiducials[0].id, 5);
  EXPECT_EQ(list->fiducials[0].ct, Eigen::Vector3d(10, 20, 30));  // RAS -> LPS
  const auto targets = dir / "targets.mrk.json";
  std::ofstream(targets) << EncodeMarkupsJson({{"femoral head", {4, 5, 6}}}, "targets");
  auto t = FindTargets(targets.string(), "");
  ASSERT_TRUE(t.ok()) << t.error().message;
  ASSERT_EQ(t->targets.size(), 1u);
  EXPECT_EQ(t->targets[0].name, "femoral head");
  EXPECT_EQ(t->targets[0].ct, Eigen::Vector3d(4, 5, 6));
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace station::server::registration
