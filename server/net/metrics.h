// Server counters and the pose latency histogram, rendered with the tracking
// pipeline's counters in the Prometheus text exposition format for GET
// /metrics. Lock-free: updated from the I/O and tracking threads.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <string>
#include <vector>

#include "server/tracking/tracking_pipeline.h"

namespace station::server::net {

class Metrics {
 public:
  // Upper bounds (us) of the latency histogram buckets; +Inf is implicit.
  static constexpr std::array<int64_t, 10> kLatencyBucketsUs = {100,  250,   500,   1000,  2000,
                                                                5000, 10000, 20000, 50000, 100000};

  // Frames in and poses out are the pipeline's counters (Extra::pipeline).
  std::atomic<int64_t> frames_rejected{0};  // agent messages answered with an error
  // Frames refused for a capture time far from the server's clock (also in
  // frames_rejected).
  std::atomic<int64_t> frames_clock_refused{0};
  std::atomic<int64_t> live_dropped{0};  // poses dropped for slow live clients
  // Browser messages refused: over a connection's rate, or naming no view.
  std::atomic<int64_t> live_rate_limited{0};
  std::atomic<int64_t> live_unknown_views{0};
  std::atomic<int64_t> http_requests{0};
  std::atomic<int64_t> accept_errors{0};        // failed accepts (e.g. out of descriptors)
  std::atomic<int64_t> connections_refused{0};  // over a connection cap
  std::atomic<int64_t> requests_refused{0};     // Host not allowed, or a foreign Origin
  std::atomic<int64_t> live_clients{0};         // gauge
  std::atomic<int64_t> agent_clients{0};        // gauge

  void ObserveLatencyUs(int64_t latency_us);

  // Values owned elsewhere, sampled at scrape time.
  struct Extra {
    // Accepted frames, queue drops, poses (visible ones), late frames and
    // incomplete sets.
    tracking::TrackingPipelineStats pipeline;
    int64_t frames_dropped_at_agents = 0;  // sequence gaps
  };
  std::string RenderPrometheus(const Extra& extra) const;

  // Latency quantile from the histogram (upper bucket bound), for tests/bench.
  int64_t LatencyCount() const { return latency_count_.load(); }

 private:
  std::array<std::atomic<int64_t>, kLatencyBucketsUs.size() + 1> latency_buckets_{};
  std::atomic<int64_t> latency_count_{0};
  std::atomic<int64_t> latency_sum_us_{0};
};

}  // namespace station::server::net
