// Connection bookkeeping and broadcast.
#include "server/net/hub.h"

#include <algorithm>

namespace station::server::net {

void Hub::AddConnection(std::weak_ptr<Connection> connection) {
  std::shared_ptr<Connection> refused;
  {
    std::lock_guard lock(mutex_);
    if (closing_) {
      refused = connection.lock();
    } else {
      // Prune the expired while we are here: the list stays as long as the
      // number of open connections.
      std::erase_if(connections_, [](const auto& w) { return w.expired(); });
      connections_.push_back(std::move(connection));
    }
  }
  if (refused) refused->Close();
}

void Hub::AddLive(std::weak_ptr<LiveClient> client) {
  std::lock_guard lock(mutex_);
  std::erase_if(live_, [](const auto& w) { return w.expired(); });
  live_.push_back(std::move(client));
}

void Hub::RemoveLive(const LiveClient* client) {
  std::lock_guard lock(mutex_);
  std::erase_if(live_, [client](const auto& w) {
    auto s = w.lock();
    return !s || s.get() == client;
  });
}

void Hub::Broadcast(const std::shared_ptr<const std::string>& text, bool droppable) {
  std::vector<std::weak_ptr<LiveClient>> copy;
  {
    std::lock_guard lock(mutex_);
    copy = live_;
  }
  for (const auto& w : copy) {
    if (auto client = w.lock()) client->Send(text, droppable);
  }
}

void Hub::BroadcastEvent(const std::shared_ptr<const std::string>& full,
                         const std::shared_ptr<const std::string>& redacted) {
  std::vector<std::weak_ptr<LiveClient>> copy;
  {
    std::lock_guard lock(mutex_);
    copy = live_;
  }
  for (const auto& w : copy) {
    if (auto client = w.lock()) client->Send(client->instructor() ? full : redacted, false);
  }
}

size_t Hub::LiveCount() const {
  std::lock_guard lock(mutex_);
  return static_cast<size_t>(
      std::count_if(live_.begin(), live_.end(), [](const auto& w) { return !w.expired(); }));
}

std::shared_ptr<AgentLink> Hub::SetAgent(size_t camera, std::weak_ptr<AgentLink> agent) {
  std::lock_guard lock(mutex_);
  std::shared_ptr<AgentLink> previous = agents_.at(camera).lock();
  agents_.at(camera) = std::move(agent);
  return previous;
}

bool Hub::ClearAgent(size_t camera, const AgentLink* agent) {
  std::lock_guard lock(mutex_);
  auto current = agents_.at(camera).lock();
  if (current && current.get() != agent) return false;
  if (!current && !agents_.at(camera).expired()) return false;
  // Expired or ours: this agent was the holder (an expired holder is the
  // agent being destroyed right now).
  agents_.at(camera).reset();
  return true;
}

std::shared_ptr<AgentLink> Hub::Agent(size_t camera) const {
  std::lock_guard lock(mutex_);
  return camera < agents_.size() ? agents_[camera].lock() : nullptr;
}

void Hub::CloseAll() {
  std::vector<std::weak_ptr<Connection>> copy;
  {
    std::lock_guard lock(mutex_);
    closing_ = true;
    copy = connections_;
  }
  for (const auto& w : copy) {
    if (auto c = w.lock()) c->Close();
  }
}

bool Hub::closing() const {
  std::lock_guard lock(mutex_);
  return closing_;
}

size_t Hub::ConnectionCount() const {
  std::lock_guard lock(mutex_);
  return static_cast<size_t>(std::count_if(connections_.begin(), connections_.end(),
                                           [](const auto& w) { return !w.expired(); }));
}

}  // namespace station::server::net
