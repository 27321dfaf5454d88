// Fuzzes the line-recording JSON reader behind every file codec: any text
// parses or fails with an Error (depth-limited), and every recorded field
// line lies within the text.
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <string>

#include "core/json_doc.h"
#include "fuzz/fuzz_check.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view text = station::fuzz::AsText(data, size);
  const auto doc = station::core::ParseJsonDoc(text, "fuzz.json", 16);
  if (!doc.ok()) {
    FUZZ_CHECK(!doc.error().message.empty(), "empty error message");
    return 0;
  }
  const int lines = 1 + static_cast<int>(std::count(text.begin(), text.end(), '\n'));
  for (const auto& [pointer, line] : doc->field_lines) {
    FUZZ_CHECK(line >= 1 && line <= lines, pointer + " at line " + std::to_string(line));
    FUZZ_CHECK(doc->LineOf(pointer) == line, "LineOf disagrees for " + pointer);
    (void)station::core::ReadablePath(pointer);
  }
  (void)station::core::DumpReadable(doc->root);
  return 0;
}
