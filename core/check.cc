// Formats and throws a CheckFailure.
#include "core/check.h"

namespace station::core {

void ThrowCheckFailure(const char* condition, const char* file, int line,
                       const std::string& message) {
  throw CheckFailure(std::string(file) + ":" + std::to_string(line) +
                     ": check failed: " + condition + (message.empty() ? "" : ": " + message));
}

}  // namespace station::core
