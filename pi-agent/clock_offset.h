// Estimates the server clock from the agent's monotonic clock with the
// server's pings (spec section 1), robustly to network jitter.
#pragma once

#include <cstddef>
#include <cstdint>
#include <deque>
#include <optional>

namespace station::agent {

// Each ping carries the server's send time S; received at local time A it
// gives o = S - A = offset - d, where d >= 0 is that ping's one-way delay.
// Queueing only ever adds delay, so the largest o over a window (the
// least-delayed ping, as NTP's minimum-delay filter, Mills 1991) is the
// best bound; half the smallest round-trip time, when known, estimates the
// remaining delay d_min (symmetric paths). The window (default 16 pings,
// about 16 s) bounds the error a drifting crystal adds (50 ppm -> 0.8 ms)
// and forgets a server restart. Not thread-safe.
class ClockOffsetEstimator {
 public:
  explicit ClockOffsetEstimator(size_t window = 16) : window_(window == 0 ? 1 : window) {}

  void AddPing(int64_t server_us, int64_t local_receive_us);
  // A measured round trip (e.g. a WebSocket ping frame), microseconds.
  void AddRoundTrip(int64_t rtt_us);
  // server_time = local_time + OffsetUs(); nullopt before the first ping.
  std::optional<int64_t> OffsetUs() const;
  // Smallest round trip in the window, if any was measured.
  std::optional<int64_t> MinRoundTripUs() const;
  size_t samples() const { return offsets_.size(); }
  void Reset();

 private:
  size_t window_;
  std::deque<int64_t> offsets_;
  std::deque<int64_t> rtts_;
};

}  // namespace station::agent
