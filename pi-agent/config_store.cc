// Validation, persistence and the config in force.
#include "pi-agent/config_store.h"

#include <filesystem>

#include "core/io/file_io.h"

namespace station::agent {

core::Result<MarkerConfigStore> MarkerConfigStore::Open(const std::string& path) {
  if (path.empty()) return MarkerConfigStore("", DefaultMarkerConfig());
  auto text = core::ReadTextFile(path);
  if (!text.ok()) return text.error();
  auto config = ParseMarkerConfig(*text, path);
  if (!config.ok()) return config.error();
  return MarkerConfigStore(path, std::move(config).value());
}

MarkerConfigStore::MarkerConfigStore(MarkerConfigStore&& other) noexcept
    : path_(std::move(other.path_)), config_(std::move(other.config_)) {}

MarkerConfig MarkerConfigStore::config() const {
  std::lock_guard lock(mutex_);
  return config_;
}

core::Result<MarkerConfig> MarkerConfigStore::Apply(const nlohmann::json& body) {
  std::lock_guard lock(mutex_);
  // "pushed config:1: markers[0].h: values must be 0..179" -> the field is named.
  auto updated = MarkerConfigFromJson(body, "pushed config", config_);
  if (!updated.ok()) return updated.error();
  if (persisted()) STATION_RETURN_IF_ERROR(Save(*updated));
  config_ = *updated;
  return updated;
}

core::Status MarkerConfigStore::Save(const MarkerConfig& config) const {
  // The file on disk parsed when it was loaded or last written; keep it as
  // the last good one unless someone broke it meanwhile.
  auto old = core::ReadTextFile(path_);
  if (old.ok() && ParseMarkerConfig(*old, path_).ok()) {
    if (auto st = core::WriteFileAtomic(last_good_path(), *old); !st.ok()) {
      return core::Fail("cannot keep the previous config as " + last_good_path() + ": " +
                        st.error().message);
    }
  }
  if (auto st = core::WriteFileAtomic(path_, ToJson(config).dump(2) + "\n"); !st.ok()) {
    return core::Fail("cannot save the config to " + path_ + ": " + st.error().message);
  }
  return core::OkStatus();
}

}  // namespace station::agent
