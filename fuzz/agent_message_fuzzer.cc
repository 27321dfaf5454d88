// Fuzzes the agent protocol decoders (agent -> server and server -> agent):
// any text must decode or fail with an Error, never crash or throw, and a
// decoded message must survive Encode -> decode.
#include <cstddef>
#include <cstdint>
#include <string>
#include <variant>

#include "core/protocol.h"
#include "fuzz/fuzz_check.h"

namespace {

using station::core::Encode;
using station::core::ParseAgentMessage;
using station::core::ParseServerToAgentMessage;

template <typename Message, typename Parse>
void CheckRoundTrip(const Message& message, Parse parse) {
  const std::string again = std::visit([](const auto& m) { return Encode(m); }, message);
  const auto reparsed = parse(again);
  FUZZ_CHECK(reparsed.ok(),
             "re-encoded message does not decode: " + again + ": " + reparsed.error().message);
  FUZZ_CHECK(reparsed->index() == message.index(), "message type changed: " + again);
  const std::string third = std::visit([](const auto& m) { return Encode(m); }, *reparsed);
  FUZZ_CHECK(third == again, "encoding is not stable: " + again + " vs " + third);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view text = station::fuzz::AsText(data, size);
  if (const auto agent = ParseAgentMessage(text); agent.ok()) {
    CheckRoundTrip(*agent, [](const std::string& t) { return ParseAgentMessage(t); });
  }
  if (const auto server = ParseServerToAgentMessage(text); server.ok()) {
    CheckRoundTrip(*server, [](const std::string& t) { return ParseServerToAgentMessage(t); });
  }
  return 0;
}
