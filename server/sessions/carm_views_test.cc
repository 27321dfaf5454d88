// C-arm positions in sessions: the view text codec, beam angles against
// closed forms, angle bands, target-view scoring and the metrics built on them.
#include "server/sessions/carm_views.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "server/sessions/session_metrics.h"

namespace station::server::sessions {
namespace {

using core::CarmAngles;

TEST(CarmViewText, CarriesTheAnglesAndReadsBack) {
  EXPECT_EQ(CarmViewText("ap", std::nullopt), "ap");
  EXPECT_EQ(CarmViewText("ap", CarmAngles{0, 0}), "ap@0,0");
  EXPECT_EQ(CarmViewText("custom", CarmAngles{23.46, -4.04}), "custom@23.5,-4");
  EXPECT_EQ(CarmViewText("custom", CarmAngles{-0.04, 0}), "custom@0,0");  // no "-0"
  const CarmPosition p = ParseCarmViewText("custom@23.5,-4");
  EXPECT_EQ(p.id, "custom");
  ASSERT_TRUE(p.angles);
  EXPECT_DOUBLE_EQ(p.angles->orbital_deg, 23.5);
  EXPECT_DOUBLE_EQ(p.angles->angular_deg, -4);
  // Old events (an id alone) and ids that merely contain '@' stay ids.
  EXPECT_FALSE(ParseCarmViewText("lat").angles);
  EXPECT_EQ(ParseCarmViewText("a@b").id, "a@b");
  EXPECT_FALSE(ParseCarmViewText("x@1,").angles);
}

TEST(BeamAngleDeg, MatchesClosedForms) {
  // Pure orbital or pure angular rotations: the beam turns by the difference.
  EXPECT_NEAR(BeamAngleDeg({0, 0}, {30, 0}), 30.0, 1e-9);
  EXPECT_NEAR(BeamAngleDeg({-45, 0}, {45, 0}), 90.0, 1e-9);
  EXPECT_NEAR(BeamAngleDeg({0, -10}, {0, 25}), 35.0, 1e-9);
  EXPECT_NEAR(BeamAngleDeg({12, 7}, {12, 7}), 0.0, 1e-9);
  // Both axes: cos(theta) = cos(o) cos(a) between AP and (o, a), since
  // d(AP) = (0, -1, 0) and d_y = -cos(o) cos(a).
  const double expected =
      std::acos(std::cos(20 * std::numbers::pi / 180) * std::cos(15 * std::numbers::pi / 180));
  EXPECT_NEAR(BeamAngleDeg({0, 0}, {20, 15}), expected * 180 / std::numbers::pi, 1e-9);
  // Symmetric.
  EXPECT_NEAR(BeamAngleDeg({20, 15}, {-5, 3}), BeamAngleDeg({-5, 3}, {20, 15}), 1e-12);
}

TEST(BandCentreDeg, BandsAreCentredOnMultiples) {
  EXPECT_EQ(BandCentreDeg(0, 15), 0);
  EXPECT_EQ(BandCentreDeg(7.4, 15), 0);
  EXPECT_EQ(BandCentreDeg(-7.4, 15), 0);
  EXPECT_EQ(BandCentreDeg(7.6, 15), 15);
  EXPECT_EQ(BandCentreDeg(-44, 15), -45);
  EXPECT_EQ(BandCentreDeg(90, 15), 90);
}

TEST(ParseTargetViews, ReadsAndNamesTheBadField) {
  auto ok = ParseTargetViews(nlohmann::json::parse(
      R"([{"name":"true AP of the hip","orbital":0,"angular":0},
          {"name":"inlet","orbital":0,"angular":40,"tolerance_deg":3}])"));
  ASSERT_TRUE(ok.ok()) << ok.error().message;
  ASSERT_EQ(ok->size(), 2u);
  EXPECT_EQ((*ok)[0].tolerance_deg, 5.0);  // the default
  EXPECT_EQ((*ok)[1].tolerance_deg, 3.0);
  EXPECT_EQ(TargetViewsToJson(*ok)[1]["angular"], 40.0);

  auto far = ParseTargetViews(nlohmann::json::parse(R"([{"name":"x","orbital":0,"angular":95}])"));
  ASSERT_FALSE(far.ok());
  EXPECT_NE(far.error().message.find("target_views[0].angular"), std::string::npos)
      << far.error().message;
  auto nameless = ParseTargetViews(nlohmann::json::parse(R"([{"orbital":0,"angular":0}])"));
  ASSERT_FALSE(nameless.ok());
  EXPECT_NE(nameless.error().message.find("name"), std::string::npos);
  auto tolerance = ParseTargetViews(
      nlohmann::json::parse(R"([{"name":"x","orbital":0,"angular":0,"tolerance_deg":0}])"));
  EXPECT_FALSE(tolerance.ok());
  EXPECT_FALSE(ParseTargetViews(nlohmann::json::object()).ok());
}

CarmShot Shot(int64_t t_us, double orbital, double angular) {
  return {t_us, {"custom", CarmAngles{orbital, angular}}};
}

TEST(ScoreTargetViews, FirstShotWithinToleranceElseTheBestShot) {
  const std::vector<TargetView> targets = {{"true AP", {0, 0}, 5}, {"lateral", {90, 0}, 5}};
  // 20, 8 and 3 degrees off AP, then 1 degree off: the third shot hits.
  const std::vector<CarmShot> shots = {
      Shot(1, 20, 0), {2, {"ap", std::nullopt}}, Shot(3, 0, 8), Shot(4, 3, 0), Shot(5, 1, 0)};
  const auto scores = ScoreTargetViews(targets, shots);
  ASSERT_EQ(scores.size(), 2u);
  EXPECT_TRUE(scores[0].achieved);
  EXPECT_EQ(scores[0].shots, 4);  // the shot without angles counts as a shot
  EXPECT_NEAR(*scores[0].error_deg, 3.0, 1e-9);
  EXPECT_EQ(*scores[0].t_us, 4);
  // Lateral never reached: the closest shot (20 degrees LAO, 70 off) and all 5 shots.
  EXPECT_FALSE(scores[1].achieved);
  EXPECT_EQ(scores[1].shots, 5);
  EXPECT_NEAR(*scores[1].error_deg, 70.0, 1e-9);
  EXPECT_EQ(*scores[1].t_us, 1);

  const auto none = ScoreTargetViews(targets, {});
  EXPECT_FALSE(none[0].achieved);
  EXPECT_FALSE(none[0].error_deg);
  EXPECT_EQ(none[0].shots, 0);
  EXPECT_TRUE(TargetViewScoresToJson(none)[0]["error_deg"].is_null());
}

MetricsInput Session(SessionMode mode, const std::vector<Event>& events) {
  MetricsInput in;
  in.mode = mode;
  in.started_us = 0;
  in.stopped_us = 10'000'000;
  in.initial_view = "ap@0,0";
  in.events = events;
  return in;
}

TEST(ComputeMetrics, TimeAndShotsPerAngleBand) {
  // AP 0-2 s, LAO 20 / CRA 5 2-6 s, LAO 22 / CRA 4 (same 15 degree band)
  // 6-8 s, the lateral preset 8-10 s.
  const std::vector<Event> events = {{2'000'000, EventKind::kView, "custom@20,5"},
                                     {6'000'000, EventKind::kView, "custom@22,4"},
                                     {8'000'000, EventKind::kView, "lateral@90,0"}};
  const SessionMetrics m = ComputeMetrics(Session(SessionMode::kLive, events));
  ASSERT_EQ(m.time_per_angle_band.size(), 3u);
  EXPECT_EQ(m.angle_band_deg, 15.0);
  const AngleBand& ap = m.time_per_angle_band[0];
  EXPECT_EQ(ap.orbital_deg, 0);
  EXPECT_DOUBLE_EQ(ap.seconds, 2.0);
  EXPECT_EQ(ap.shots, 0);  // the initial view is no shot
  const AngleBand& lao = m.time_per_angle_band[1];
  EXPECT_EQ(lao.orbital_deg, 15);
  EXPECT_EQ(lao.angular_deg, 0);
  EXPECT_DOUBLE_EQ(lao.seconds, 6.0);
  EXPECT_EQ(lao.shots, 2);
  EXPECT_EQ(m.time_per_angle_band[2].orbital_deg, 90);
  EXPECT_DOUBLE_EQ(m.time_per_angle_band[2].seconds, 2.0);
  EXPECT_EQ(m.carm_positions, 3);
  EXPECT_EQ(m.non_preset_shots, 2);
  // The preset metrics stay: by view id, "custom" for off-preset positions.
  EXPECT_DOUBLE_EQ(m.time_per_view_s.at("ap"), 2.0);
  EXPECT_DOUBLE_EQ(m.time_per_view_s.at("custom"), 6.0);
  EXPECT_DOUBLE_EQ(m.time_per_view_s.at("lateral"), 2.0);
  EXPECT_EQ(m.shots, 3);
  const auto j = MetricsToJson(m);
  EXPECT_EQ(j["time_per_angle_band"].size(), 3u);
  EXPECT_EQ(j["time_per_angle_band"][1]["seconds"], 6.0);
}

TEST(ComputeMetrics, OldEventsWithoutAnglesKeepThePresetMetrics) {
  const std::vector<Event> events = {{4'000'000, EventKind::kView, "lat"}};
  MetricsInput in = Session(SessionMode::kLive, events);
  in.initial_view = "ap";
  const SessionMetrics m = ComputeMetrics(in);
  EXPECT_TRUE(m.time_per_angle_band.empty());
  EXPECT_EQ(m.carm_positions, 0);
  EXPECT_DOUBLE_EQ(m.time_per_view_s.at("ap"), 4.0);
  EXPECT_DOUBLE_EQ(m.time_per_view_s.at("lat"), 6.0);
}

TEST(ComputeMetrics, ScoresTargetViewsFromRealisticShots) {
  // Realistic mode: shots carry their angles, or stand where the C-arm last stopped.
  const std::vector<Event> events = {{1'000'000, EventKind::kShot, "custom@12,0"},
                                     {2'000'000, EventKind::kView, "custom@3,2"},
                                     {3'000'000, EventKind::kShot, "custom"},
                                     {4'000'000, EventKind::kShot, "custom@1,0"}};
  const std::vector<TargetView> targets = {{"true AP of the hip", {0, 0}, 5}};
  MetricsInput in = Session(SessionMode::kRealistic, events);
  in.target_views = targets;
  const SessionMetrics m = ComputeMetrics(in);
  ASSERT_EQ(m.target_views.size(), 1u);
  EXPECT_TRUE(m.target_views[0].achieved);
  EXPECT_EQ(m.target_views[0].shots, 2);  // the second shot, at (3, 2): 3.6 degrees off
  EXPECT_NEAR(*m.target_views[0].error_deg, BeamAngleDeg({3, 2}, {0, 0}), 1e-9);
  EXPECT_LT(*m.target_views[0].error_deg, 5.0);
  EXPECT_EQ(m.shots, 3);
  const auto j = MetricsToJson(m)["target_views"][0];
  EXPECT_EQ(j["name"], "true AP of the hip");
  EXPECT_EQ(j["achieved"], true);
  EXPECT_EQ(j["shots"], 2);
  EXPECT_EQ(j["shot"]["orbital"], 3.0);
}

}  // namespace
}  // namespace station::server::sessions
