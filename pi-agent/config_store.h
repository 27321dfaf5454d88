// The agent's marker config in force and its file: a config pushed by the
// server is validated in full against the one in force, then saved
// atomically (the previous file kept as `<file>.last-good`) before it is
// used, so the agent restarts with what the dashboard applied.
#pragma once

#include <mutex>
#include <nlohmann/json.hpp>
#include <string>

#include "core/result.h"
#include "pi-agent/marker_config.h"

namespace station::agent {

class MarkerConfigStore {
 public:
  // Loads `path` (errors name file, line and field); an empty path: the
  // defaults, and pushed configs are used but not saved.
  static core::Result<MarkerConfigStore> Open(const std::string& path);

  // `body` (a `config` message: a partial update, as the file's schema) on
  // top of the config in force. Error (naming the field, nothing changed):
  // invalid, or the file cannot be written. The new config otherwise.
  core::Result<MarkerConfig> Apply(const nlohmann::json& body);

  // Thread-safe snapshots.
  MarkerConfig config() const;
  const std::string& path() const { return path_; }
  bool persisted() const { return !path_.empty(); }
  // `<path>.last-good`: the file as it was before the last applied push.
  std::string last_good_path() const { return path_ + ".last-good"; }

  MarkerConfigStore(MarkerConfigStore&& other) noexcept;

 private:
  MarkerConfigStore(std::string path, MarkerConfig config)
      : path_(std::move(path)), config_(std::move(config)) {}
  core::Status Save(const MarkerConfig& config) const;

  std::string path_;
  mutable std::mutex mutex_;  // guards config_ and the file
  MarkerConfig config_;
};

}  // namespace station::agent
