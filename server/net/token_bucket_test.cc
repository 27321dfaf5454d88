// Tests of the per-connection token bucket.
#include "server/net/token_bucket.h"

#include <gtest/gtest.h>

namespace station::server::net {
namespace {

TEST(TokenBucket, AllowsTheBurstThenTheRate) {
  TokenBucket bucket(/*rate_per_s=*/10, /*burst=*/5);
  int taken = 0;
  for (int i = 0; i < 100; ++i) taken += bucket.Take(1'000'000) ? 1 : 0;
  EXPECT_EQ(taken, 5);  // the burst, all at one instant
  // Over the next 2 s, one message per ms: 10/s of them pass.
  taken = 0;
  for (int64_t t = 1'001'000; t <= 3'000'000; t += 1000) taken += bucket.Take(t) ? 1 : 0;
  EXPECT_EQ(taken, 20);
  // A quiet spell refills to the burst, no further.
  taken = 0;
  for (int i = 0; i < 100; ++i) taken += bucket.Take(60'000'000) ? 1 : 0;
  EXPECT_EQ(taken, 5);
  // A clock that goes back grants nothing extra.
  EXPECT_FALSE(bucket.Take(0));
}

TEST(TokenBucket, RejectsBadParameters) {
  EXPECT_THROW(TokenBucket(0, 5), std::exception);
  EXPECT_THROW(TokenBucket(5, 0.5), std::exception);
}

}  // namespace
}  // namespace station::server::net
