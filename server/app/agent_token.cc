// Agent token resolution and generation.
#include "server/app/agent_token.h"

#include <sodium.h>
#include <sys/stat.h>

#include "core/io/file_io.h"

namespace station::server::app {
namespace {

core::Status CheckToken(const std::string& token, const std::string& source) {
  // 16 characters at least: a shorter one is within reach of guessing over
  // the LAN (failed upgrades are slowed, not counted per address).
  if (token.size() < kMinTokenLength || token.size() > 256) {
    return core::Fail(source + ": the agent token must be " + std::to_string(kMinTokenLength) +
                      " to 256 characters (it has " + std::to_string(token.size()) + ")");
  }
  for (unsigned char c : token) {
    if (c <= 0x20 || c >= 0x7f)
      return core::Fail(source + ": the agent token must be printable ASCII without spaces");
  }
  return core::OkStatus();
}

}  // namespace

std::string GenerateToken() {
  STATION_CHECK(sodium_init() >= 0, "libsodium failed to initialise");
  unsigned char bytes[32];
  randombytes_buf(bytes, sizeof bytes);
  std::string out(2 * sizeof bytes + 1, '\0');
  sodium_bin2hex(out.data(), out.size(), bytes, sizeof bytes);
  out.pop_back();  // the terminating NUL
  return out;
}

core::Result<AgentToken> ResolveAgentToken(const std::string& flag, const char* env,
                                           const std::filesystem::path& data_dir) {
  if (!flag.empty()) {
    STATION_RETURN_IF_ERROR(CheckToken(flag, "--agent-token"));
    return AgentToken{flag, "--agent-token", false};
  }
  if (env != nullptr && *env != '\0') {
    STATION_RETURN_IF_ERROR(CheckToken(env, "STATION_AGENT_TOKEN"));
    return AgentToken{env, "STATION_AGENT_TOKEN", false};
  }
  const std::filesystem::path file = data_dir / "agent-token";
  std::error_code ec;
  if (std::filesystem::exists(file, ec)) {
    auto text = core::ReadTextFile(file, 4096);
    if (!text.ok()) return text.error();
    std::string token = *text;
    while (!token.empty() && (token.back() == '\n' || token.back() == '\r')) token.pop_back();
    STATION_RETURN_IF_ERROR(CheckToken(token, file.string()));
    return AgentToken{token, file.string(), false};
  }
  std::filesystem::create_directories(data_dir, ec);
  if (ec) return core::Fail("--data: cannot create '" + data_dir.string() + "': " + ec.message());
  const std::string token = GenerateToken();
  // A secret: created readable by the station's user only (umask during the
  // atomic write, so there is no moment it is world-readable).
  const mode_t old_mask = ::umask(077);
  const auto written = core::WriteFileAtomic(file, token + "\n");
  ::umask(old_mask);
  STATION_RETURN_IF_ERROR(written);
  return AgentToken{token, file.string(), true};
}

}  // namespace station::server::app
