// Agent -> server messages of colour tuning (issue 14), beside the
// AgentMessage set of protocol.h (docs/interfaces.md): the marker config the
// agent uses, sent after hello and after each pushed config it applied, and
// the `error` with which it refuses a pushed config. Both echo the push's
// "request" id. Decoders treat their input as untrusted.
#pragma once

#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>
#include <variant>

#include "core/protocol.h"
#include "core/result.h"

namespace station::core {

// `{"type":"config","camera","request","persisted","config":{"markers":[...],"max_per_id"}}`:
// `config` in the schema of the agent's marker file; `request` empty after
// hello; `persisted`: saved to the agent's config file.
struct AgentConfigMessage {
  std::string camera;
  std::string request;
  bool persisted = false;
  nlohmann::json config = nlohmann::json::object();
};

// `{"type":"error","message","request"}`: a pushed config refused, the
// message naming the field.
struct AgentErrorMessage {
  std::string message;
  std::string request;
};

using AgentReply = std::variant<AgentConfigMessage, AgentErrorMessage>;

// nullopt when `text` is not of these types (the caller's error from
// ParseAgentMessage stands); otherwise the message, or an error naming the
// field ("config: config.markers: missing").
std::optional<Result<AgentReply>> ParseAgentReply(std::string_view text,
                                                  const ProtocolLimits& limits = {});

std::string Encode(const AgentConfigMessage& m);
std::string Encode(const AgentErrorMessage& m);

}  // namespace station::core
