// Prometheus text rendering of the server's metrics.
#include "server/net/metrics.h"

#include <sstream>

namespace station::server::net {

void Metrics::ObserveLatencyUs(int64_t latency_us) {
  size_t i = 0;
  while (i < kLatencyBucketsUs.size() && latency_us > kLatencyBucketsUs[i]) ++i;
  latency_buckets_[i].fetch_add(1, std::memory_order_relaxed);
  latency_count_.fetch_add(1, std::memory_order_relaxed);
  latency_sum_us_.fetch_add(latency_us, std::memory_order_relaxed);
}

std::string Metrics::RenderPrometheus(const Extra& extra) const {
  std::ostringstream o;
  auto counter = [&](const char* name, const char* help, int64_t value) {
    o << "# HELP " << name << ' ' << help << "\n# TYPE " << name << " counter\n"
      << name << ' ' << value << '\n';
  };
  auto gauge = [&](const char* name, const char* help, int64_t value) {
    o << "# HELP " << name << ' ' << help << "\n# TYPE " << name << " gauge\n"
      << name << ' ' << value << '\n';
  };
  counter("station_frames_in_total", "Agent frames accepted.", extra.pipeline.frames_in);
  counter("station_frames_rejected_total", "Agent messages rejected with an error.",
          frames_rejected.load());
  counter("station_frames_clock_refused_total",
          "Frames refused for a capture time far from the server's clock.",
          frames_clock_refused.load());
  counter("station_live_rate_limited_total",
          "Browser messages dropped over their connection's rate limit.", live_rate_limited.load());
  counter("station_live_unknown_views_total", "Browser view/shot messages naming no known view.",
          live_unknown_views.load());
  counter("station_frames_dropped_total", "Frames the agents dropped (sequence gaps).",
          extra.frames_dropped_at_agents);
  counter("station_pipeline_dropped_total", "Frames dropped by the full tracking queue.",
          extra.pipeline.frames_dropped);
  counter("station_late_frames_total", "Frames that arrived after their instant was posed.",
          extra.pipeline.sync.late_frames);
  counter("station_clock_jumps_total", "Capture-time jumps the synchroniser restarted at.",
          extra.pipeline.sync.clock_jumps);
  counter("station_incomplete_sets_total", "Frame sets posed without every camera.",
          extra.pipeline.sync.incomplete_sets);
  counter("station_timed_out_sets_total", "Frame sets posed after waiting for a camera in vain.",
          extra.pipeline.sync.timed_out_sets);
  counter("station_poses_out_total", "Poses broadcast to live clients.", extra.pipeline.poses_out);
  counter("station_poses_visible_total", "Poses with the tool visible.",
          extra.pipeline.poses_visible);
  counter("station_live_dropped_total", "Poses dropped for slow live clients.",
          live_dropped.load());
  counter("station_http_requests_total", "HTTP requests served.", http_requests.load());
  counter("station_accept_errors_total", "Failed accepts (the listener backs off).",
          accept_errors.load());
  counter("station_connections_refused_total", "Connections closed at once: over a cap.",
          connections_refused.load());
  counter("station_requests_refused_total", "Requests refused: Host not allowed, foreign Origin.",
          requests_refused.load());
  gauge("station_live_clients", "Connected /ws/live clients.", live_clients.load());
  gauge("station_agent_clients", "Connected /ws/agent clients.", agent_clients.load());
  const char* h = "station_pose_latency_us";
  o << "# HELP " << h << " Receipt of the last frame of a set to broadcast of its pose (us).\n"
    << "# TYPE " << h << " histogram\n";
  int64_t cumulative = 0;
  for (size_t i = 0; i < kLatencyBucketsUs.size(); ++i) {
    cumulative += latency_buckets_[i].load();
    o << h << "_bucket{le=\"" << kLatencyBucketsUs[i] << "\"} " << cumulative << '\n';
  }
  cumulative += latency_buckets_.back().load();
  o << h << "_bucket{le=\"+Inf\"} " << cumulative << '\n'
    << h << "_sum " << latency_sum_us_.load() << '\n'
    << h << "_count " << latency_count_.load() << '\n';
  return o.str();
}

}  // namespace station::server::net
