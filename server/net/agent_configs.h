// The marker config each agent says it uses (its `config` message after
// hello and after each push), and the pushes waiting for the agent's answer
// (its `config` or `error`, matched by the "request" id the push carried).
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "core/agent_reply.h"
#include "core/result.h"

namespace station::server::net {

struct ReportedConfig {
  nlohmann::json config;    // {"markers":[...],"max_per_id":N}, as the agent sent it
  bool persisted = false;   // saved to the agent's config file
  int64_t reported_us = 0;  // steady clock
};

// Thread-safe. Cameras by registry slot.
class AgentConfigs {
 public:
  explicit AgentConfigs(size_t num_cameras) : reported_(num_cameras) {}

  // From the agent session (I/O thread). An answer to a waiting push
  // completes it.
  void OnConfig(size_t camera, const core::AgentConfigMessage& message, int64_t now_us);
  void OnError(size_t camera, const core::AgentErrorMessage& message);
  // The agent disconnected: what it reported no longer holds for a new one.
  void OnDisconnected(size_t camera);
  std::optional<ReportedConfig> Reported(size_t camera) const;

  // A new request id for a push to `camera`; Wait for its answer.
  std::string Begin(size_t camera);
  // The agent's answer: its config in force, or an InvalidArgument error
  // with the agent's message; Unavailable after `timeout` or when the agent
  // disconnected first. Ends the request.
  core::Result<ReportedConfig> Wait(const std::string& request, std::chrono::milliseconds timeout);

 private:
  struct Pending {
    size_t camera = 0;
    std::optional<core::Result<ReportedConfig>> answer;
  };
  mutable std::mutex mutex_;
  std::condition_variable answered_;
  std::vector<std::optional<ReportedConfig>> reported_;
  std::map<std::string, Pending> pending_;
  uint64_t next_id_ = 1;
};

}  // namespace station::server::net
