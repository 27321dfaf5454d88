// Tests of static file serving: index and dashboard, content types, and
// refusal of every way out of the web folder.
#include "server/net/static_files.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <fstream>

namespace station::server::net {
namespace {

class StaticFilesTest : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = std::filesystem::temp_directory_path() /
            ("station_static_" + std::to_string(::getpid()) + "_" +
             ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::create_directories(root_ / "web" / "js");
    Write(root_ / "web" / "index.html", "<h1>index</h1>");
    Write(root_ / "web" / "dashboard.html", "dash");
    Write(root_ / "web" / "js" / "app.js", "x=1");
    Write(root_ / "web" / ".secret", "no");
    Write(root_ / "outside.txt", "secret");
    std::filesystem::create_symlink(root_ / "outside.txt", root_ / "web" / "link.txt");
  }
  void TearDown() override { std::filesystem::remove_all(root_); }
  static void Write(const std::filesystem::path& p, const std::string& s) { std::ofstream(p) << s; }
  std::filesystem::path root_;
};

TEST_F(StaticFilesTest, ServesIndexDashboardAndAssets) {
  StaticFiles files(root_ / "web");
  auto index = files.Serve("/");
  ASSERT_TRUE(index);
  EXPECT_EQ(index->body, "<h1>index</h1>");
  EXPECT_EQ(index->content_type, "text/html; charset=utf-8");
  ASSERT_TRUE(files.Serve("/dashboard"));
  EXPECT_EQ(files.Serve("/dashboard")->body, "dash");
  auto js = files.Serve("/js/app.js");
  ASSERT_TRUE(js);
  EXPECT_EQ(js->content_type, "text/javascript; charset=utf-8");
  EXPECT_FALSE(files.Serve("/missing.css"));
  EXPECT_FALSE(files.Serve("/js"));
}

TEST_F(StaticFilesTest, RefusesTraversalHiddenFilesAndLinksOut) {
  StaticFiles files(root_ / "web");
  for (const char* p : {"/../outside.txt", "/js/../../outside.txt", "/.secret", "/link.txt",
                        "/js//app.js", "/..\\outside.txt", "relative"}) {
    EXPECT_FALSE(files.Serve(p)) << p;
  }
  StaticFiles none{std::filesystem::path()};
  EXPECT_FALSE(none.Serve("/"));
}

}  // namespace
}  // namespace station::server::net
