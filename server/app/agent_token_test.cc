// Tests of the agent token resolution: flag, environment, generated file,
// and the built-in demo calibration parsing.
#include "server/app/agent_token.h"

#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <fstream>

#include "core/files.h"
#include "server/app/demo_data.h"

namespace station::server::app {
namespace {

std::filesystem::path TempDir(const std::string& name) {
  auto d = std::filesystem::temp_directory_path() /
           ("station_token_" + std::to_string(::getpid()) + name);
  std::filesystem::remove_all(d);
  return d;
}

TEST(ResolveAgentToken, FlagThenEnvironmentThenFile) {
  const auto dir = TempDir("order");
  auto flag = ResolveAgentToken("flag-token-0123456", "env-token-01234567", dir);
  ASSERT_TRUE(flag.ok());
  EXPECT_EQ(flag->token, "flag-token-0123456");
  auto env = ResolveAgentToken("", "env-token-01234567", dir);
  ASSERT_TRUE(env.ok());
  EXPECT_EQ(env->token, "env-token-01234567");
  EXPECT_FALSE(std::filesystem::exists(dir));
  EXPECT_FALSE(ResolveAgentToken("short", nullptr, dir).ok());
  // 15 characters: refused at start (issue 15), 16 taken.
  EXPECT_FALSE(ResolveAgentToken("fifteen-chars-x", nullptr, dir).ok());
  EXPECT_FALSE(ResolveAgentToken("", "fifteen-chars-x", dir).ok());
  EXPECT_TRUE(ResolveAgentToken("sixteen-chars-xy", nullptr, dir).ok());
  EXPECT_FALSE(ResolveAgentToken("has space in it", nullptr, dir).ok());
}

TEST(ResolveAgentToken, GeneratesOnceAndKeepsItPrivate) {
  const auto dir = TempDir("gen");
  auto first = ResolveAgentToken("", nullptr, dir);
  ASSERT_TRUE(first.ok()) << first.error().message;
  EXPECT_TRUE(first->generated);
  EXPECT_EQ(first->token.size(), 64u);
  struct stat st {};
  ASSERT_EQ(::stat((dir / "agent-token").c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0600u);
  auto second = ResolveAgentToken("", "", dir);
  ASSERT_TRUE(second.ok());
  EXPECT_FALSE(second->generated);
  EXPECT_EQ(second->token, first->token);
  EXPECT_NE(GenerateToken(), GenerateToken());
  std::filesystem::remove_all(dir);
}

TEST(DemoCalibration, ParsesToTwoCameras) {
  auto c = core::ParseCalibration(DemoCalibrationJson(), "demo");
  ASSERT_TRUE(c.ok()) << c.error().message;
  ASSERT_EQ(c->cameras.size(), 2u);
  EXPECT_EQ(c->cameras[0].name(), "left");
  EXPECT_EQ(c->cameras[1].name(), "right");
  EXPECT_EQ(c->cameras[0].width(), 1920);
}

}  // namespace
}  // namespace station::server::app
