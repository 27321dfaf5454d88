// The agents' config reports and config errors: round trips, the request id
// echoed, fields named in errors, other types left to ParseAgentMessage.
#include "core/agent_reply.h"

#include <gtest/gtest.h>

namespace station::core {
namespace {

TEST(AgentReply, ConfigReportRoundTripsWithItsRequest) {
  const nlohmann::json config = {{"markers", {{{"id", 4}, {"h", {172, 6}}}}}, {"max_per_id", 1}};
  auto c = ParseAgentReply(Encode(AgentConfigMessage{"left", "config-7", true, config}));
  ASSERT_TRUE(c && c->ok()) << (c ? c->error().message : "not a reply");
  const auto& report = std::get<AgentConfigMessage>(**c);
  EXPECT_EQ(report.camera, "left");
  EXPECT_EQ(report.request, "config-7");
  EXPECT_TRUE(report.persisted);
  EXPECT_EQ(report.config, config);
  auto after_hello = ParseAgentReply(Encode(AgentConfigMessage{"left", "", false, config}));
  ASSERT_TRUE(after_hello && after_hello->ok());
  EXPECT_EQ(std::get<AgentConfigMessage>(**after_hello).request, "");
  EXPECT_FALSE(std::get<AgentConfigMessage>(**after_hello).persisted);
}

TEST(AgentReply, ErrorRoundTripsWithItsRequest) {
  auto e = ParseAgentReply(Encode(AgentErrorMessage{"pushed config: markers[0].h: bad", "r1"}));
  ASSERT_TRUE(e && e->ok());
  EXPECT_EQ(std::get<AgentErrorMessage>(**e).message, "pushed config: markers[0].h: bad");
  EXPECT_EQ(std::get<AgentErrorMessage>(**e).request, "r1");
}

TEST(AgentReply, BadRepliesNameTheField) {
  const std::pair<const char*, const char*> cases[] = {
      {R"({"type":"config","camera":"left","config":{}})", "config: config.markers"},
      {R"({"type":"config","camera":"left"})", "config: config"},
      {R"({"type":"config","camera":"","config":{"markers":[]}})", "config: camera"},
      {R"({"type":"config","camera":"left","config":{"markers":[]},"persisted":1})",
       "config: persisted"},
      {R"({"type":"error","message":"x","request":7})", "error: request"},
      {R"({"type":"error"})", "error: message"},
  };
  for (const auto& [text, what] : cases) {
    auto r = ParseAgentReply(text);
    ASSERT_TRUE(r) << text;
    ASSERT_FALSE(r->ok()) << text;
    EXPECT_EQ(r->error().message.rfind(what, 0), 0u) << text << " -> " << r->error().message;
  }
}

TEST(AgentReply, OtherMessagesAreNotReplies) {
  EXPECT_FALSE(ParseAgentReply(R"({"type":"frame","camera":"left"})"));
  EXPECT_FALSE(ParseAgentReply("not json"));
  EXPECT_FALSE(ParseAgentReply(R"(["config"])"));
  EXPECT_FALSE(ParseAgentReply(std::string(70 * 1024, ' ')));
}

}  // namespace
}  // namespace station::core
