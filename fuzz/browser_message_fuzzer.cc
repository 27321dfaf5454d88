// Fuzzes the browser protocol decoders: what browsers send (view, shot) and
// what they receive (pose, session and registration events; the replay and
// test tools read these back). Decoding never crashes or throws, and a
// decoded message survives Encode -> decode.
#include <cstddef>
#include <cstdint>
#include <string>
#include <variant>

#include "core/protocol.h"
#include "fuzz/fuzz_check.h"

namespace {

using station::core::Encode;

template <typename Parse>
void CheckStable(std::string_view text, Parse parse) {
  const auto first = parse(text);
  if (!first.ok()) return;
  const std::string again = Encode(*first);
  const auto second = parse(again);
  FUZZ_CHECK(second.ok(),
             "re-encoded message does not decode: " + again + ": " + second.error().message);
  FUZZ_CHECK(Encode(*second) == again, "encoding is not stable: " + again);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view text = station::fuzz::AsText(data, size);
  if (const auto browser = station::core::ParseBrowserMessage(text); browser.ok()) {
    const std::string again = std::visit([](const auto& m) { return Encode(m); }, *browser);
    const auto second = station::core::ParseBrowserMessage(again);
    FUZZ_CHECK(second.ok(), "re-encoded browser message does not decode: " + again);
  }
  CheckStable(text, [](std::string_view t) { return station::core::ParsePoseMessage(t); });
  CheckStable(text, [](std::string_view t) { return station::core::ParseSessionEvent(t); });
  CheckStable(text, [](std::string_view t) { return station::core::ParseRegistrationEvent(t); });
  return 0;
}
