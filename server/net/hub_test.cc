// Tests of the hub: broadcast to live clients, agent replacement, shutdown.
#include "server/net/hub.h"

#include <gtest/gtest.h>

namespace station::server::net {
namespace {

struct FakeLive : LiveClient {
  void Send(std::shared_ptr<const std::string> text, bool droppable) override {
    received.push_back(*text);
    last_droppable = droppable;
  }
  void Close() override { ++closed; }
  std::vector<std::string> received;
  bool last_droppable = false;
  int closed = 0;
};

struct FakeAgent : AgentLink {
  void Send(std::string) override {}
  void Close() override { ++closed; }
  void Replace() override { ++replaced; }
  int closed = 0, replaced = 0;
};

TEST(Hub, BroadcastsToLiveClientsOnly) {
  Hub hub(2);
  auto a = std::make_shared<FakeLive>(), b = std::make_shared<FakeLive>();
  hub.AddLive(a);
  hub.AddLive(b);
  {
    auto gone = std::make_shared<FakeLive>();
    hub.AddLive(gone);
  }
  EXPECT_EQ(hub.LiveCount(), 2u);
  hub.Broadcast(std::make_shared<const std::string>("pose"), true);
  hub.RemoveLive(b.get());
  hub.Broadcast(std::make_shared<const std::string>("cameras"), false);
  EXPECT_EQ(a->received, (std::vector<std::string>{"pose", "cameras"}));
  EXPECT_FALSE(a->last_droppable);
  EXPECT_EQ(b->received, (std::vector<std::string>{"pose"}));
}

TEST(Hub, ANewAgentReplacesTheOldOneForItsCamera) {
  Hub hub(2);
  auto first = std::make_shared<FakeAgent>(), second = std::make_shared<FakeAgent>();
  EXPECT_EQ(hub.SetAgent(1, first), nullptr);
  EXPECT_EQ(hub.SetAgent(1, second), first);
  EXPECT_FALSE(hub.ClearAgent(1, first.get()));  // no longer the holder
  EXPECT_EQ(hub.Agent(1), second);
  EXPECT_TRUE(hub.ClearAgent(1, second.get()));
  EXPECT_EQ(hub.Agent(1), nullptr);
  EXPECT_EQ(hub.Agent(7), nullptr);
}

TEST(Hub, CloseAllClosesEveryConnectionAndRefusesNewOnes) {
  Hub hub(1);
  auto live = std::make_shared<FakeLive>();
  auto agent = std::make_shared<FakeAgent>();
  hub.AddConnection(live);
  hub.AddConnection(agent);
  EXPECT_EQ(hub.ConnectionCount(), 2u);
  hub.CloseAll();
  EXPECT_TRUE(hub.closing());
  EXPECT_EQ(live->closed, 1);
  EXPECT_EQ(agent->closed, 1);
  auto late = std::make_shared<FakeLive>();
  hub.AddConnection(late);
  EXPECT_EQ(late->closed, 1);
}

}  // namespace
}  // namespace station::server::net
