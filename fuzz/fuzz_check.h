// FUZZ_CHECK: an invariant of a fuzz target (a decoded value re-encodes and
// decodes again, ...). A failure prints what broke and aborts, which
// libFuzzer reports as a crash and saves the input.
#pragma once

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <string_view>

#define FUZZ_CHECK(condition, what)                                                               \
  do {                                                                                            \
    if (!(condition)) {                                                                           \
      std::fprintf(stderr, "FUZZ_CHECK failed: %s: %s\n", #condition, std::string(what).c_str()); \
      std::abort();                                                                               \
    }                                                                                             \
  } while (false)

namespace station::fuzz {

inline std::string_view AsText(const uint8_t* data, size_t size) {
  return {reinterpret_cast<const char*>(data), size};
}

}  // namespace station::fuzz
