// A token bucket: at most `burst` events at once and `rate_per_s` on
// average (per /ws/live connection: browsers' view and shot messages).
#pragma once

#include <cstdint>

namespace station::server::net {

// Not thread-safe: one per connection, used on its strand.
class TokenBucket {
 public:
  // Precondition: rate_per_s > 0, burst >= 1. Starts full.
  TokenBucket(double rate_per_s, double burst);
  // Takes one token at steady time `now_us`; false when none is left.
  bool Take(int64_t now_us);

 private:
  double rate_per_us_;
  double burst_;
  double tokens_;
  int64_t last_us_ = INT64_MIN;
};

}  // namespace station::server::net
