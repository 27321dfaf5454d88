// The hub: who is connected. Live browser clients for broadcast, the agent
// currently holding each camera, and every connection for shutdown. Holds
// weak_ptrs only; sessions own themselves through their handlers.
#pragma once

#include <cstddef>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

namespace station::server::net {

// Every connection can be asked to close (gracefully: a close frame for
// websockets). Thread-safe: implementations post to their own strand.
class Connection {
 public:
  virtual ~Connection() = default;
  virtual void Close() = 0;
};

// A /ws/live client. `droppable` messages (poses) may be dropped when the
// client's bounded queue is full; others (status, events) are kept.
class LiveClient : public Connection {
 public:
  virtual void Send(std::shared_ptr<const std::string> text, bool droppable) = 0;
  // Whether the client showed an instructor token (`auth` message); it then
  // receives events in full. Thread-safe.
  virtual bool instructor() const { return false; }
};

// A /ws/agent client that said hello for a camera.
class AgentLink : public Connection {
 public:
  virtual void Send(std::string text) = 0;
  // Another connection took over the camera: close this one with a reason.
  virtual void Replace() = 0;
};

// Thread-safe. Broadcast copies the live clients under the lock and sends
// outside it, so a client's work never runs under the hub's lock.
class Hub {
 public:
  explicit Hub(size_t num_cameras) : agents_(num_cameras) {}

  void AddConnection(std::weak_ptr<Connection> connection);
  void AddLive(std::weak_ptr<LiveClient> client);
  void RemoveLive(const LiveClient* client);
  void Broadcast(const std::shared_ptr<const std::string>& text, bool droppable);
  // An event never dropped: `full` to instructors' clients, `redacted` to
  // the others (session events without trainee, task and metrics).
  void BroadcastEvent(const std::shared_ptr<const std::string>& full,
                      const std::shared_ptr<const std::string>& redacted);
  size_t LiveCount() const;

  // Makes `agent` the holder of `camera`; returns the previous live holder.
  std::shared_ptr<AgentLink> SetAgent(size_t camera, std::weak_ptr<AgentLink> agent);
  // Releases `camera` if `agent` still holds it; true if it did.
  bool ClearAgent(size_t camera, const AgentLink* agent);
  std::shared_ptr<AgentLink> Agent(size_t camera) const;

  // Asks every connection to close; new connections are refused afterwards.
  void CloseAll();
  bool closing() const;
  size_t ConnectionCount() const;

 private:
  mutable std::mutex mutex_;
  bool closing_ = false;
  std::vector<std::weak_ptr<Connection>> connections_;
  std::vector<std::weak_ptr<LiveClient>> live_;
  std::vector<std::weak_ptr<AgentLink>> agents_;  // by camera index
};

}  // namespace station::server::net
