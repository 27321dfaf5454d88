// Tests of the Prometheus rendering of the server metrics.
#include "server/net/metrics.h"

#include <gtest/gtest.h>

namespace station::server::net {
namespace {

TEST(Metrics, RendersCountersGaugesAndACumulativeHistogram) {
  Metrics m;
  m.live_clients = 3;
  for (int64_t us : {50, 300, 300, 900, 250000}) m.ObserveLatencyUs(us);
  Metrics::Extra extra;
  extra.pipeline.frames_in = 10;
  extra.frames_dropped_at_agents = 4;
  const std::string text = m.RenderPrometheus(extra);
  EXPECT_NE(text.find("# TYPE station_frames_in_total counter\nstation_frames_in_total 10\n"),
            std::string::npos);
  EXPECT_NE(text.find("station_frames_dropped_total 4\n"), std::string::npos);
  EXPECT_NE(text.find("# TYPE station_live_clients gauge\nstation_live_clients 3\n"),
            std::string::npos);
  EXPECT_NE(text.find("station_pose_latency_us_bucket{le=\"100\"} 1\n"), std::string::npos);
  EXPECT_NE(text.find("station_pose_latency_us_bucket{le=\"500\"} 3\n"), std::string::npos);
  EXPECT_NE(text.find("station_pose_latency_us_bucket{le=\"100000\"} 4\n"), std::string::npos);
  EXPECT_NE(text.find("station_pose_latency_us_bucket{le=\"+Inf\"} 5\n"), std::string::npos);
  EXPECT_NE(text.find("station_pose_latency_us_sum 251550\n"), std::string::npos);
  EXPECT_NE(text.find("station_pose_latency_us_count 5\n"), std::string::npos);
}

}  // namespace
}  // namespace station::server::net
