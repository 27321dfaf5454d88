// The clock readings the station uses, in one place (at the edge of core,
// which itself reads no clock): microseconds (the
// protocol's time unit) on the monotonic and the wall clock.
#pragma once

#include <chrono>
#include <cstdint>

namespace station::core {

// Microseconds on std::chrono::steady_clock: monotonic, for capture times,
// intervals and deadlines (never jumps with NTP).
inline int64_t SteadyNowUs() {
  return std::chrono::duration_cast<std::chrono::microseconds>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

// Microseconds since the Unix epoch (wall clock), for stored timestamps.
inline int64_t SystemNowUs() {
  return std::chrono::duration_cast<std::chrono::microseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

// Milliseconds elapsed on the steady clock since `start`, for timings.
inline double MsSince(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start)
      .count();
}

}  // namespace station::core
