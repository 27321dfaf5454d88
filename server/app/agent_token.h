// The agent token: from the command line, the environment, or generated with
// a CSPRNG and kept in the data folder so agents keep working across restarts.
#pragma once

#include <cstddef>
#include <filesystem>
#include <string>

#include "core/result.h"

namespace station::server::app {

struct AgentToken {
  std::string token;
  std::string source;  // "--agent-token", "STATION_AGENT_TOKEN" or the file's path
  bool generated = false;
};

inline constexpr size_t kMinTokenLength = 16;

// 32 random bytes (libsodium randombytes_buf) as 64 hex digits.
std::string GenerateToken();

// `flag` (may be empty) wins, then `env` (may be null or empty), then the
// file data_dir/agent-token (created with mode 0600 when absent).
core::Result<AgentToken> ResolveAgentToken(const std::string& flag, const char* env,
                                           const std::filesystem::path& data_dir);

}  // namespace station::server::app
