// Tests of the calibration card codec and paths.
#include "calib/card.h"

#include <gtest/gtest.h>

#include <fstream>

#include "tests/support/temp_dir.h"

namespace station::calib {
namespace {

TEST(CardPathFor, ReplacesJsonSuffix) {
  EXPECT_EQ(CardPathFor("out/calibration.json"),
            std::filesystem::path("out/calibration.card.json"));
  EXPECT_EQ(CardPathFor("left.cam.json"), std::filesystem::path("left.cam.card.json"));
  EXPECT_EQ(CardPathFor("tool"), std::filesystem::path("tool.card.json"));
}

TEST(Card, RoundTrip) {
  CalibrationCard card;
  card.command = "frame";
  card.created_utc = NowUtcIso8601();
  card.output = "calibration.json";
  card.inputs = {{"frame", "frame.json", "abc"}};
  card.cameras = {{"left", 0.31, 12, 1.0, true}, {"right", 1.5, 12, 1.0, false}};
  card.metrics = {{"reconstruction_rms_mm", 0.4}};
  card.thresholds = {{"max_rms_px", 1.0}};
  card.pass = false;
  card.summary = {"line one", "line two"};
  auto back = ParseCard(EncodeCard(card), "card");
  ASSERT_TRUE(back.ok()) << back.error().message;
  EXPECT_EQ(back->command, "frame");
  EXPECT_EQ(back->created_utc.size(), 20u);
  ASSERT_EQ(back->cameras.size(), 2u);
  EXPECT_EQ(back->cameras[1].name, "right");
  EXPECT_FALSE(back->cameras[1].pass);
  EXPECT_DOUBLE_EQ(back->metrics.at("reconstruction_rms_mm"), 0.4);
  EXPECT_EQ(back->summary, card.summary);
  EXPECT_FALSE(back->pass);
}

TEST(Card, ParseNamesBadField) {
  auto r = ParseCard("{\"card_version\":1,\n\"command\":3}", "x.card.json");
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error().message.find("x.card.json:2"), std::string::npos) << r.error().message;
}

TEST(Sha256OfFile, KnownDigest) {
  const auto dir = testing::MakeTempDir("card-test");
  const auto path = dir / "abc.txt";
  std::ofstream(path) << "abc";
  EXPECT_EQ(Sha256OfFile(path), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  EXPECT_EQ(Sha256OfFile(dir / "missing"), "");
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace station::calib
