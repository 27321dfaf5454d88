// Test helper for the crash-safety test: records a scripted pose stream into
// a running session until it is killed.
//
// Usage: sessions_recording_helper DB SESSION_ID RATE_HZ
// DB: an SQLite file, or a postgresql:// URL.
// Sample k has t_us = t_first + k * period, produced at that wall-clock
// instant, so the parent can tell from the database exactly what was lost.
// Prints "ready T_FIRST_US PERIOD_US" once the first sample is queued.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <thread>

#include "core/io/clock.h"
#include "server/sessions/accounts.h"
#include "server/sessions/pg_connection.h"
#include "server/sessions/pg_session_store.h"
#include "server/sessions/sample_recorder.h"
#include "server/sessions/sqlite_session_store.h"

namespace {

station::core::Result<std::unique_ptr<station::server::sessions::SessionStore>> OpenStore(
    const std::string& where) {
  namespace s = station::server::sessions;
  if (s::IsPgUrl(where)) {
    auto pg = s::PgSessionStore::Open(where);
    if (!pg.ok()) return pg.error();
    return std::unique_ptr<s::SessionStore>(std::move(pg).value());
  }
  auto lite = s::SqliteSessionStore::Open(where);
  if (!lite.ok()) return lite.error();
  return std::unique_ptr<s::SessionStore>(std::move(lite).value());
}

}  // namespace

int main(int argc, char** argv) {
  using station::server::sessions::Sample;
  if (argc != 4) {
    std::fprintf(stderr, "usage: %s DB SESSION_ID RATE_HZ\n", argv[0]);
    return 2;
  }
  auto store = OpenStore(argv[1]);
  if (!store.ok()) {
    std::fprintf(stderr, "%s\n", store.error().message.c_str());
    return 1;
  }
  const int64_t session_id = std::atoll(argv[2]);
  const double rate_hz = std::atof(argv[3]);
  if (session_id <= 0 || !(rate_hz > 0 && rate_hz <= 10000)) {
    std::fprintf(stderr, "bad SESSION_ID or RATE_HZ\n");
    return 2;
  }
  const auto period_us = static_cast<int64_t>(std::llround(1e6 / rate_hz));
  station::server::sessions::SampleRecorder recorder(**store, session_id);

  const int64_t t_first_us = station::core::SystemNowUs();
  const auto steady_first = std::chrono::steady_clock::now();
  for (int64_t k = 0;; ++k) {
    std::this_thread::sleep_until(steady_first + std::chrono::microseconds(k * period_us));
    Sample s;
    s.t_us = t_first_us + k * period_us;
    s.visible = true;
    const double t = static_cast<double>(k * period_us) * 1e-6;
    s.tip[0] = 100.0 * std::cos(t);
    s.tip[1] = 100.0 * std::sin(t);
    s.tip[2] = 10.0 * t;
    s.rms_mm = 0.2;
    s.cameras = "left,right";
    s.view = "ap";
    if (!recorder.Add(std::move(s))) {
      std::fprintf(stderr, "recorder queue full at sample %lld\n", static_cast<long long>(k));
      return 1;
    }
    if (k == 0) {
      std::printf("ready %lld %lld\n", static_cast<long long>(t_first_us),
                  static_cast<long long>(period_us));
      std::fflush(stdout);
    }
  }
}
