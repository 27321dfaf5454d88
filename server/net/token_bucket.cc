// Token bucket refill and take.
#include "server/net/token_bucket.h"

#include <algorithm>

#include "core/check.h"

namespace station::server::net {

TokenBucket::TokenBucket(double rate_per_s, double burst)
    : rate_per_us_(rate_per_s * 1e-6), burst_(burst), tokens_(burst) {
  STATION_CHECK(rate_per_s > 0 && burst >= 1, "token bucket: rate must be > 0 and burst >= 1");
}

bool TokenBucket::Take(int64_t now_us) {
  if (last_us_ != INT64_MIN && now_us > last_us_)
    tokens_ = std::min(burst_, tokens_ + static_cast<double>(now_us - last_us_) * rate_per_us_);
  last_us_ = std::max(last_us_, now_us);
  if (tokens_ < 1) return false;
  tokens_ -= 1;
  return true;
}

}  // namespace station::server::net
