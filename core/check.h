// STATION_CHECK: broken preconditions are bugs. They throw CheckFailure, which
// the server catches at the request or connection boundary.
#pragma once

#include <stdexcept>
#include <string>

namespace station::core {

class CheckFailure : public std::logic_error {
 public:
  using std::logic_error::logic_error;
};

[[noreturn]] void ThrowCheckFailure(const char* condition, const char* file, int line,
                                    const std::string& message);

}  // namespace station::core

#define STATION_CHECK(condition, message)                                            \
  do {                                                                               \
    if (!(condition)) {                                                              \
      ::station::core::ThrowCheckFailure(#condition, __FILE__, __LINE__, (message)); \
    }                                                                                \
  } while (false)
