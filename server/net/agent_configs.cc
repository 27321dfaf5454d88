// Reported agent configs and pushes waiting for their answer.
#include "server/net/agent_configs.h"

namespace station::server::net {

void AgentConfigs::OnConfig(size_t camera, const core::AgentConfigMessage& message,
                            int64_t now_us) {
  std::lock_guard lock(mutex_);
  if (camera >= reported_.size()) reported_.resize(camera + 1);
  ReportedConfig r{message.config, message.persisted, now_us};
  reported_[camera] = r;
  auto it = pending_.find(message.request);
  if (message.request.empty() || it == pending_.end() || it->second.camera != camera) return;
  it->second.answer = core::Result<ReportedConfig>(r);
  answered_.notify_all();
}

void AgentConfigs::OnError(size_t camera, const core::AgentErrorMessage& message) {
  std::lock_guard lock(mutex_);
  auto it = pending_.find(message.request);
  if (message.request.empty() || it == pending_.end() || it->second.camera != camera) return;
  it->second.answer = core::Result<ReportedConfig>(core::Fail(message.message));
  answered_.notify_all();
}

void AgentConfigs::OnDisconnected(size_t camera) {
  std::lock_guard lock(mutex_);
  if (camera < reported_.size()) reported_[camera].reset();
  for (auto& [id, p] : pending_) {
    if (p.camera == camera && !p.answer) {
      p.answer = core::Result<ReportedConfig>(
          core::Unavailable("the agent disconnected before it answered"));
    }
  }
  answered_.notify_all();
}

std::optional<ReportedConfig> AgentConfigs::Reported(size_t camera) const {
  std::lock_guard lock(mutex_);
  if (camera >= reported_.size()) return std::nullopt;
  return reported_[camera];
}

std::string AgentConfigs::Begin(size_t camera) {
  std::lock_guard lock(mutex_);
  const std::string id = "config-" + std::to_string(next_id_++);
  pending_[id] = Pending{camera, std::nullopt};
  return id;
}

core::Result<ReportedConfig> AgentConfigs::Wait(const std::string& request,
                                                std::chrono::milliseconds timeout) {
  std::unique_lock lock(mutex_);
  auto it = pending_.find(request);
  if (it == pending_.end()) return core::NotFound("no config request '" + request + "'");
  answered_.wait_for(lock, timeout, [&] { return it->second.answer.has_value(); });
  core::Result<ReportedConfig> answer =
      it->second.answer ? std::move(*it->second.answer)
                        : core::Result<ReportedConfig>(core::Unavailable(
                              "the agent did not answer within " + std::to_string(timeout.count()) +
                              " ms (an older pi-agent?)"));
  pending_.erase(it);
  return answer;
}

}  // namespace station::server::net
