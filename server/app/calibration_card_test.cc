// Tests of reading the calibration card beside a calibration file.
#include "server/app/calibration_card.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <fstream>

namespace station::server::app {
namespace {

namespace fs = std::filesystem;

class CardTest : public ::testing::Test {
 protected:
  CardTest() {
    dir_ = fs::temp_directory_path() /
           ("station_card_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  ~CardTest() override { fs::remove_all(dir_); }
  void Write(const std::string& name, const std::string& text) {
    std::ofstream(dir_ / name) << text;
  }
  fs::path dir_;
};

TEST_F(CardTest, FindsTheCardBesideTheCalibration) {
  EXPECT_EQ(CardPathFor("/x/calibration.json"), fs::path("/x/calibration.card.json"));
  auto none = LoadCardBeside(dir_ / "calibration.json");
  ASSERT_TRUE(none.ok());
  EXPECT_TRUE(none->is_null());
  Write(
      "calibration.card.json",
      R"({"card_version":1,"command":"wand","pass":true,"cameras":[{"name":"left","rms_px":0.31,"pass":true}]})");
  auto card = LoadCardBeside(dir_ / "calibration.json");
  ASSERT_TRUE(card.ok()) << card.error().message;
  EXPECT_EQ((*card)["command"], "wand");
  EXPECT_EQ((*card)["cameras"][0]["name"], "left");
}

TEST_F(CardTest, ABadCardIsAnErrorNamingTheFile) {
  Write("calibration.card.json", "{not json");
  auto bad = LoadCardBeside(dir_ / "calibration.json");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.error().message.find("calibration.card.json"), std::string::npos);
  Write("calibration.card.json", R"({"card_version":2})");
  auto version = LoadCardBeside(dir_ / "calibration.json");
  ASSERT_FALSE(version.ok());
  EXPECT_NE(version.error().message.find("card_version"), std::string::npos);
}

}  // namespace
}  // namespace station::server::app
