// Pushed marker configs: full validation (the error names the field and
// nothing changes), atomic persistence with the previous file kept, and
// the agent started without a config file.
#include "pi-agent/config_store.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <set>

#include "core/io/file_io.h"

namespace station::agent {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

class MarkerConfigStoreTest : public ::testing::Test {
 protected:
  MarkerConfigStoreTest()
      : dir_(fs::temp_directory_path() /
             ("config_store_" + std::to_string(::getpid()) + "_" +
              ::testing::UnitTest::GetInstance()->current_test_info()->name())) {
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    path_ = (dir_ / "markers.json").string();
    std::ofstream(path_) << R"({"markers":[{"id":1,"name":"green","h":[45,80]},)"
                         << R"({"id":4,"name":"red","h":[170,8]}]})";
  }
  ~MarkerConfigStoreTest() override { fs::remove_all(dir_); }
  static std::string Read(const std::string& path) {
    auto text = core::ReadTextFile(path);
    return text.ok() ? *text : "";
  }

  fs::path dir_;
  std::string path_;
};

TEST_F(MarkerConfigStoreTest, AValidPushIsUsedSavedAndSurvivesARestart) {
  auto store = MarkerConfigStore::Open(path_);
  ASSERT_TRUE(store.ok()) << store.error().message;
  const std::string before = Read(path_);
  // A partial update, as the dashboard sends it (with the message's own keys).
  auto applied = store->Apply(json::parse(
      R"({"type":"config","request":"r1","markers":[{"id":4,"h":[172,6],"s":[120,255]}]})"));
  ASSERT_TRUE(applied.ok()) << applied.error().message;
  const MarkerSpec* red = applied->Find(4);
  ASSERT_NE(red, nullptr);
  EXPECT_EQ(red->h_min, 172);
  EXPECT_EQ(red->h_max, 6);
  EXPECT_EQ(red->s_min, 120);
  EXPECT_EQ(red->v_min, 50);  // not named: kept
  ASSERT_NE(applied->Find(1), nullptr);
  EXPECT_EQ(applied->Find(1)->h_min, 45);
  EXPECT_EQ(store->config().Find(4)->h_min, 172);
  // The previous file is kept as it was; the new one is what a restart loads.
  EXPECT_EQ(Read(store->last_good_path()), before);
  auto reopened = MarkerConfigStore::Open(path_);
  ASSERT_TRUE(reopened.ok()) << reopened.error().message;
  EXPECT_EQ(ToJson(reopened->config()), ToJson(*applied));
  // No temp file left beside them.
  std::set<std::string> names;
  for (const auto& entry : fs::directory_iterator(dir_)) names.insert(entry.path().filename());
  EXPECT_EQ(names, (std::set<std::string>{"markers.json", "markers.json.last-good"}));
}

TEST_F(MarkerConfigStoreTest, AnInvalidPushNamesTheFieldAndChangesNothing) {
  auto store = MarkerConfigStore::Open(path_);
  ASSERT_TRUE(store.ok()) << store.error().message;
  const std::string before = Read(path_);
  const json original = ToJson(store->config());
  const std::pair<const char*, const char*> cases[] = {
      {R"({"markers":[{"id":4,"h":[172,190]}]})", "markers[0].h"},
      {R"({"markers":[{"id":1},{"id":4,"s":[200,100]}]})", "markers[1].s"},
      {R"({"markers":[{"id":1,"v":[10]}]})", "markers[0].v"},
      {R"({"markers":[{"id":1,"min_circularity":1.5}]})", "markers[0].min_circularity"},
      {R"({"markers":[{"h":[1,2]}]})", "markers[0].id"},
      {R"({"markers":[{"id":1,"h":"red"}]})", "markers[0].h"},
      {R"({"max_per_id":0})", "max_per_id"},
  };
  for (const auto& [body, field] : cases) {
    auto applied = store->Apply(json::parse(body));
    ASSERT_FALSE(applied.ok()) << body;
    EXPECT_NE(applied.error().message.find(field), std::string::npos)
        << body << " -> " << applied.error().message;
    EXPECT_EQ(applied.error().message.rfind("pushed config: ", 0), 0u) << applied.error().message;
  }
  EXPECT_EQ(ToJson(store->config()), original);
  EXPECT_EQ(Read(path_), before);
  EXPECT_FALSE(fs::exists(store->last_good_path()));
}

TEST_F(MarkerConfigStoreTest, WithoutAFileThePushIsUsedButNotSaved) {
  auto store = MarkerConfigStore::Open("");
  ASSERT_TRUE(store.ok());
  EXPECT_FALSE(store->persisted());
  EXPECT_EQ(ToJson(store->config()), ToJson(DefaultMarkerConfig()));
  auto applied = store->Apply(json::parse(R"({"markers":[{"id":2,"v":[80,255]}]})"));
  ASSERT_TRUE(applied.ok()) << applied.error().message;
  EXPECT_EQ(store->config().Find(2)->v_min, 80);
}

TEST_F(MarkerConfigStoreTest, AConfigThatCannotBeSavedIsRejected) {
  auto store = MarkerConfigStore::Open(path_);
  ASSERT_TRUE(store.ok());
  // The folder replaced by a file: no one, root included, can write there.
  fs::remove_all(dir_);
  std::ofstream(dir_.string()) << "not a folder";
  auto applied = store->Apply(json::parse(R"({"markers":[{"id":1,"h":[50,70]}]})"));
  ASSERT_FALSE(applied.ok());
  EXPECT_NE(applied.error().message.find("cannot save the config to " + path_), std::string::npos)
      << applied.error().message;
  EXPECT_EQ(store->config().Find(1)->h_min, 45);  // the old config stays in force
  fs::remove(dir_);
  fs::create_directories(dir_);
}

TEST_F(MarkerConfigStoreTest, ABadFileIsAnErrorNamingFileAndField) {
  std::ofstream(path_) << R"({"markers":[{"id":1,"h":[45,800]}]})";
  auto store = MarkerConfigStore::Open(path_);
  ASSERT_FALSE(store.ok());
  EXPECT_NE(store.error().message.find(path_), std::string::npos) << store.error().message;
  EXPECT_NE(store.error().message.find("markers[0].h"), std::string::npos) << store.error().message;
}

}  // namespace
}  // namespace station::agent
