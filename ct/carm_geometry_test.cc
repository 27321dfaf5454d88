// Tests of the C-arm projection against hand-computed pixels, so that a sign
// flip in any angle or axis fails.
#include "ct/carm_geometry.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>

namespace station::ct {
namespace {

// Default geometry at 512 x 512: pixel 300/512 = 0.5859375 mm, focal length
// f = 1020 / 0.5859375 = 1740.8 px, principal point (255.5, 255.5).
constexpr double kCentre = 255.5;

View ViewAt(double orbital, double angular, const Eigen::Vector3d& iso = Eigen::Vector3d::Zero()) {
  return MakeView(CarmGeometry{}, ViewSpec{"t", "T", orbital, angular}, iso, 512, 512);
}

Eigen::Vector2d Pixel(const View& view, const Eigen::Vector3d& x) {
  auto p = Project(view.P, x);
  EXPECT_TRUE(p.has_value());
  return p.value_or(Eigen::Vector2d::Zero());
}

TEST(CarmGeometry, ApSourceIsPosteriorAndLeftIsImageRight) {
  const View ap = ViewAt(0, 0);
  EXPECT_DOUBLE_EQ(ap.pixel_mm, 0.5859375);
  // Source 700 mm posterior (+y in LPS).
  EXPECT_TRUE(SourceOf(ap.P).isApprox(Eigen::Vector3d(0, 700, 0), 1e-9));
  EXPECT_TRUE(Pixel(ap, Eigen::Vector3d::Zero()).isApprox(Eigen::Vector2d(kCentre, kCentre)));
  // 10 mm to the patient's left at the isocentre depth (700 mm from the
  // source): 1740.8 * 10 / 700 = 24.8686 px to the right.
  const Eigen::Vector2d left = Pixel(ap, Eigen::Vector3d(10, 0, 0));
  EXPECT_NEAR(left.x(), 280.368571, 1e-5);
  EXPECT_NEAR(left.y(), kCentre, 1e-9);
  // 10 mm superior: up in the image.
  const Eigen::Vector2d up = Pixel(ap, Eigen::Vector3d(0, 0, 10));
  EXPECT_NEAR(up.x(), kCentre, 1e-9);
  EXPECT_NEAR(up.y(), 230.631429, 1e-5);
  // Magnification: a point 100 mm nearer the detector (anterior) spreads more:
  // 1740.8 * 10 / 800.
  EXPECT_NEAR(Pixel(ap, Eigen::Vector3d(10, -100, 0)).x(), kCentre + 21.76, 1e-9);
}

TEST(CarmGeometry, LateralDetectorAtPatientsLeft) {
  const View lateral = ViewAt(90, 0);
  EXPECT_TRUE(SourceOf(lateral.P).isApprox(Eigen::Vector3d(-700, 0, 0), 1e-9));
  // Posterior is image right, superior is up.
  EXPECT_NEAR(Pixel(lateral, Eigen::Vector3d(0, 10, 0)).x(), 280.368571, 1e-5);
  EXPECT_NEAR(Pixel(lateral, Eigen::Vector3d(0, 0, 10)).y(), 230.631429, 1e-5);
}

TEST(CarmGeometry, LaoAndRaoMoveTheDetectorLeftAndRight) {
  const double s = 700 / std::sqrt(2.0);
  // LAO 45: detector left-anterior, so the source is right-posterior.
  EXPECT_TRUE(SourceOf(ViewAt(45, 0).P).isApprox(Eigen::Vector3d(-s, s, 0), 1e-9));
  // RAO 45: detector right-anterior, source left-posterior.
  EXPECT_TRUE(SourceOf(ViewAt(-45, 0).P).isApprox(Eigen::Vector3d(s, s, 0), 1e-9));
}

TEST(CarmGeometry, CranialTiltsTheDetectorTowardsTheHead) {
  const View cra = ViewAt(0, 30);
  // Source posterior and inferior: (0, 700 cos 30, -700 sin 30).
  EXPECT_TRUE(SourceOf(cra.P).isApprox(Eigen::Vector3d(0, 606.217783, -350), 1e-8));
  // (0, 0, 10): depth (x - s).d = 705 mm, v_c = -8.660254 mm, so
  // v = 255.5 + 1740.8 * -8.660254 / 705 = 234.115929.
  const Eigen::Vector2d up = Pixel(cra, Eigen::Vector3d(0, 0, 10));
  EXPECT_NEAR(up.x(), kCentre, 1e-9);
  EXPECT_NEAR(up.y(), 234.115929, 1e-5);
  // Caudal mirrors it: the source goes superior.
  EXPECT_NEAR(SourceOf(ViewAt(0, -30).P).z(), 350, 1e-8);
}

TEST(CarmGeometry, IsocentreProjectsToTheImageCentreAtAnyAngle) {
  const Eigen::Vector3d iso(12, -150, 230);
  for (double orbital : {-120.0, -45.0, 0.0, 30.0, 90.0, 180.0}) {
    for (double angular : {-40.0, 0.0, 25.0}) {
      const View view = ViewAt(orbital, angular, iso);
      EXPECT_TRUE(Pixel(view, iso).isApprox(Eigen::Vector2d(kCentre, kCentre), 1e-9));
      EXPECT_NEAR((SourceOf(view.P) - iso).norm(), 700, 1e-9);
    }
  }
}

TEST(CarmGeometry, PointsBehindTheSourceDoNotProject) {
  EXPECT_FALSE(Project(ViewAt(0, 0).P, Eigen::Vector3d(0, 800, 0)).has_value());
}

TEST(CarmGeometry, NonSquareImagesKeepSquarePixels) {
  const View view =
      MakeView(CarmGeometry{}, ViewSpec{"w", "W", 0, 0}, Eigen::Vector3d::Zero(), 640, 480);
  EXPECT_DOUBLE_EQ(view.pixel_mm, 300.0 / 640.0);
  EXPECT_TRUE(Pixel(view, Eigen::Vector3d::Zero()).isApprox(Eigen::Vector2d(319.5, 239.5)));
}

TEST(PWorld, ComposesTheRegistration) {
  const View view = ViewAt(30, 10);
  core::RigidTransform ct_from_world{
      Eigen::AngleAxisd(0.4, Eigen::Vector3d(0.2, 1, 0.3).normalized()).toRotationMatrix(),
      Eigen::Vector3d(15, -40, 7)};
  const Eigen::Matrix<double, 3, 4> p_world = PWorld(view, ct_from_world);
  for (const Eigen::Vector3d& x_in_world :
       {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(30, -20, 50), Eigen::Vector3d(-5, 60, 10)}) {
    const auto a = Project(p_world, x_in_world);
    const auto b = Project(view.P, ct_from_world * x_in_world);
    ASSERT_TRUE(a && b);
    EXPECT_TRUE(a->isApprox(*b, 1e-9));
  }
}

TEST(CarmGeometry, ValidateRejectsImpossibleGeometry) {
  EXPECT_TRUE(CarmGeometry{}.Validate().ok());
  EXPECT_FALSE((CarmGeometry{1020, 1100, 300}).Validate().ok());
  EXPECT_FALSE((CarmGeometry{1020, 700, -1}).Validate().ok());
  EXPECT_FALSE((CarmGeometry{NAN, 700, 300}).Validate().ok());
}

TEST(ViewSpecs, DefaultsAndParsing) {
  const auto presets = DefaultPresets();
  std::vector<std::string> ids;
  for (const auto& p : presets) ids.push_back(p.id);
  EXPECT_THAT(ids, ::testing::ElementsAre("ap", "lao45", "rao45", "lateral", "inlet", "outlet"));
  auto parsed = ParseViewSpecs(nlohmann::json::parse(
      R"([{"id":"ap","label":"AP","orbital":0,"angular":0},{"id":"x","orbital":20,"angular":-5}])"));
  ASSERT_TRUE(parsed.ok()) << parsed.error().message;
  EXPECT_EQ(parsed->size(), 2u);
  EXPECT_EQ((*parsed)[1].label, "x");
  EXPECT_DOUBLE_EQ((*parsed)[1].angular_deg, -5);
  EXPECT_FALSE(ParseViewSpecs(nlohmann::json::parse("[]")).ok());
  EXPECT_FALSE(ParseViewSpecs(nlohmann::json::parse(R"([{"id":"a"}])")).ok());
  EXPECT_FALSE(
      ParseViewSpecs(
          nlohmann::json::parse(
              R"([{"id":"a","orbital":0,"angular":0},{"id":"a","orbital":1,"angular":0}])"))
          .ok());
  EXPECT_FALSE(
      ParseViewSpecs(nlohmann::json::parse(R"([{"id":"a","orbital":0,"angular":120}])")).ok());
}

TEST(ViewJson, HasTheSpecFields) {
  const nlohmann::json json = ViewJson(ViewAt(0, 0));
  for (const char* key :
       {"id", "label", "angles", "width", "height", "P", "sdd_mm", "sid_mm", "pixel_mm"}) {
    EXPECT_TRUE(json.contains(key)) << key;
  }
  EXPECT_EQ(json["P"].size(), 3u);
  EXPECT_EQ(json["P"][0].size(), 4u);
  EXPECT_EQ(json["angles"]["orbital"], 0.0);
  EXPECT_EQ(json["sdd_mm"], 1020.0);
}

}  // namespace
}  // namespace station::ct
