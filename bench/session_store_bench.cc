// session_store_bench: N simulated stations recording at 120 Hz in the
// recorder's 50 ms batches, into one PostgreSQL (a real server started in a
// temporary folder, fsync on) and, in the same run, into SQLite (one file
// per station, as stations run today). Prints sustained rows/s, batch
// commit latency (p50, p99, max) and bytes per sample on disk.
//
//   build/release/bin/session_store_bench [--stations 4,20] [--seconds 10]
#include <CLI/CLI.hpp>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "server/sessions/pg_session_store.h"
#include "server/sessions/pg_test_cluster.h"
#include "server/sessions/sqlite_session_store.h"

namespace sessions = station::server::sessions;
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

namespace {

struct Config {
  std::vector<int> stations = {4, 20};
  double seconds = 10;
  double rate_hz = 120;
  int batch_ms = 50;
};

struct StationResult {
  int64_t rows = 0;
  int64_t errors = 0;
  std::vector<double> commit_ms;
};

struct RunResult {
  std::string backend;
  int stations = 0;
  double offered_rows_s = 0, rows_s = 0, p50_ms = 0, p99_ms = 0, max_ms = 0, bytes_per_sample = 0;
  int64_t errors = 0;
};

sessions::Sample BenchSample(int64_t t_us, int64_t k) {
  sessions::Sample s;
  s.t_us = t_us;
  s.visible = k % 50 != 0;  // now and then the tool is hidden
  const double t = static_cast<double>(k) / 120.0;
  s.tip[0] = 80 * std::cos(t);
  s.tip[1] = 80 * std::sin(t);
  s.tip[2] = 5 * t;
  s.rotation[0] = std::cos(t / 2);
  s.rotation[3] = std::sin(t / 2);
  s.rms_mm = 0.21;
  s.cameras = "left,right";
  s.view = "ap";
  return s;
}

// One station: every batch period, the samples due by now in one Append,
// timed. A slow commit makes the next batch bigger, as in the recorder.
StationResult RunStation(sessions::SessionStore& store, int64_t session_id, const Config& c) {
  StationResult out;
  const auto start = Clock::now();
  const auto end = start + std::chrono::duration<double>(c.seconds);
  int64_t sent = 0;
  for (auto next = start; next < end;) {
    next += std::chrono::milliseconds(c.batch_ms);
    std::this_thread::sleep_until(next);
    const double elapsed_s = std::chrono::duration<double>(Clock::now() - start).count();
    const auto due = static_cast<int64_t>(elapsed_s * c.rate_hz);
    std::vector<sessions::Sample> batch;
    for (; sent < due; ++sent) batch.push_back(BenchSample(sent * 8333, sent));
    const auto t0 = Clock::now();
    const bool ok = store.Append(session_id, batch, {}).ok();
    out.commit_ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
    if (ok) {
      out.rows += static_cast<int64_t>(batch.size());
    } else {
      ++out.errors;
    }
  }
  return out;
}

int64_t StartSession(sessions::SessionStore& store, int station) {
  auto who = store.FindInstructor("bench").value();
  const int64_t instructor = who ? who->id : store.AddInstructor("bench", "x", 1).value();
  const int64_t id = store
                         .CreateSession("trainee " + std::to_string(station), "bench",
                                        sessions::SessionMode::kLive, instructor, 1)
                         .value();
  (void)store.MarkStarted(id, 1, "", "", "ap");
  return id;
}

double Percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<size_t>(p * static_cast<double>(v.size())))];
}

RunResult Measure(const std::string& backend, std::vector<sessions::SessionStore*> stores,
                  const Config& c) {
  std::vector<int64_t> ids;
  for (size_t i = 0; i < stores.size(); ++i) ids.push_back(StartSession(*stores[i], int(i)));
  std::vector<StationResult> results(stores.size());
  std::vector<std::thread> threads;
  for (size_t i = 0; i < stores.size(); ++i) {
    threads.emplace_back([&, i] { results[i] = RunStation(*stores[i], ids[i], c); });
  }
  for (auto& t : threads) t.join();
  RunResult r;
  r.backend = backend;
  r.stations = static_cast<int>(stores.size());
  r.offered_rows_s = c.rate_hz * static_cast<double>(stores.size());
  std::vector<double> all;
  int64_t rows = 0;
  for (const auto& s : results) {
    rows += s.rows;
    r.errors += s.errors;
    all.insert(all.end(), s.commit_ms.begin(), s.commit_ms.end());
  }
  r.rows_s = static_cast<double>(rows) / c.seconds;
  r.p50_ms = Percentile(all, 0.50);
  r.p99_ms = Percentile(all, 0.99);
  r.max_ms = all.empty() ? 0 : *std::max_element(all.begin(), all.end());
  return r;
}

RunResult RunPg(sessions::testing::PgTestCluster& cluster, int n, const Config& c) {
  const std::string url = cluster.CreateDatabase().value();
  std::vector<std::unique_ptr<sessions::PgSessionStore>> owned;
  std::vector<sessions::SessionStore*> stores;
  for (int i = 0; i < n; ++i) {
    sessions::PgSessionStoreOptions options;
    options.station_name = "bay-" + std::to_string(i + 1);
    owned.push_back(sessions::PgSessionStore::Open(url, options).value());
    stores.push_back(owned.back().get());
  }
  RunResult r = Measure("postgresql", stores, c);
  // Settled size: VACUUM so free-space and visibility maps exist, as on a
  // server that has run a while.
  (void)sessions::PgConnection::Connect(url, 5).value()->Exec("VACUUM samples");
  const int64_t bytes = owned[0]->SamplesDiskBytes().value();
  const auto rows = static_cast<double>(r.rows_s * c.seconds);
  r.bytes_per_sample = rows > 0 ? static_cast<double>(bytes) / rows : 0;
  return r;
}

RunResult RunSqlite(const fs::path& dir, int n, const Config& c) {
  std::vector<std::unique_ptr<sessions::SqliteSessionStore>> owned;
  std::vector<sessions::SessionStore*> stores;
  for (int i = 0; i < n; ++i) {
    sessions::SqliteSessionStoreOptions options;
    options.station_name = "bay-" + std::to_string(i + 1);
    owned.push_back(
        sessions::SqliteSessionStore::Open(dir / ("s" + std::to_string(i) + ".db"), options)
            .value());
    stores.push_back(owned.back().get());
  }
  RunResult r = Measure("sqlite", stores, c);
  owned.clear();  // closing checkpoints the WAL into the file
  uintmax_t bytes = 0;
  for (int i = 0; i < n; ++i) bytes += fs::file_size(dir / ("s" + std::to_string(i) + ".db"));
  const auto rows = static_cast<double>(r.rows_s * c.seconds);
  r.bytes_per_sample = rows > 0 ? static_cast<double>(bytes) / rows : 0;
  return r;
}

void Print(const RunResult& r) {
  std::printf("%-10s %8d %10.0f %10.0f %8.2f %8.2f %8.1f %10.0f %7lld\n", r.backend.c_str(),
              r.stations, r.offered_rows_s, r.rows_s, r.p50_ms, r.p99_ms, r.max_ms,
              r.bytes_per_sample, static_cast<long long>(r.errors));
  std::fflush(stdout);
}

}  // namespace

int main(int argc, char** argv) {
  Config c;
  CLI::App app{"session_store_bench: stations at 120 Hz into PostgreSQL and SQLite"};
  app.add_option("--stations", c.stations, "station counts to run")->delimiter(',');
  app.add_option("--seconds", c.seconds, "recording time per run")->check(CLI::Range(1.0, 600.0));
  app.add_option("--rate", c.rate_hz, "samples per second per station")
      ->check(CLI::Range(1.0, 1000.0));
  CLI11_PARSE(app, argc, argv);

  auto cluster = sessions::testing::PgTestCluster::Start({.durable = true});
  if (!cluster.ok()) {
    std::fprintf(stderr, "session_store_bench: %s\n", cluster.error().message.c_str());
    return 1;
  }
  std::printf(
      "%.0f s per run, %.0f Hz, %d ms batches; PostgreSQL fsync on, SQLite synchronous=FULL\n",
      c.seconds, c.rate_hz, c.batch_ms);
  std::printf("%-10s %8s %10s %10s %8s %8s %8s %10s %7s\n", "store", "stations", "offered/s",
              "rows/s", "p50 ms", "p99 ms", "max ms", "bytes/row", "errors");
  for (int n : c.stations) {
    Print(RunPg(**cluster, n, c));
    const fs::path dir = fs::temp_directory_path() / ("session_store_bench_" + std::to_string(n));
    fs::remove_all(dir);
    fs::create_directories(dir);
    Print(RunSqlite(dir, n, c));
    fs::remove_all(dir);
  }
  return 0;
}
