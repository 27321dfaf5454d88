// Benchmark of station-server (issue 4 targets): server-side pose latency
// with 4 cameras x 120 Hz and 50 live clients on loopback, single-core
// ingestion rate and CPU per camera-frame, and the tip RMS on the synthetic
// rig against its Cramér-Rao noise floor computed in the same run.
#include <spdlog/spdlog.h>
#include <sys/resource.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <random>
#include <thread>

#include "core/protocol.h"
#include "server/station_server.h"
#include "server/tracking/pose_estimator.h"
#include "server/tracking/synchroniser.h"
#include "tests/support/synthetic_rig.h"
#include "tests/support/ws_client.h"

namespace {

using namespace station;
using namespace std::chrono_literals;

int64_t SteadyUs() {
  return std::chrono::duration_cast<std::chrono::microseconds>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}
int64_t SystemUs() {
  return std::chrono::duration_cast<std::chrono::microseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}
double CpuSeconds(int who) {
  rusage u{};
  getrusage(who, &u);
  return static_cast<double>(u.ru_utime.tv_sec + u.ru_stime.tv_sec) +
         1e-6 * static_cast<double>(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}
double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  return v[static_cast<size_t>(q * static_cast<double>(v.size() - 1) + 0.5)];
}

// The latency bench's loopback clients: browsers and agents (each agent has
// said hello for its camera).
struct LatencyClients {
  std::vector<std::unique_ptr<testing::WsClient>> live;
  std::vector<std::unique_ptr<testing::WsClient>> agents;
};

LatencyClients ConnectClients(const server::StationServer& srv, const testing::Rig& rig,
                              int clients, double fps, const std::string& agent_token) {
  LatencyClients out;
  for (int i = 0; i < clients; ++i) out.live.push_back(testing::WsClient::Connect(srv.port(), {}));
  for (size_t c = 0; c < rig.cameras.size(); ++c) {
    testing::WsConnectOptions a;
    a.target = "/ws/agent";
    a.bearer_token = agent_token;
    out.agents.push_back(testing::WsClient::Connect(srv.port(), a));
    const auto& cam = rig.cameras[c];
    out.agents.back()->Send(
        core::Encode(core::HelloMessage{cam.name(), cam.width(), cam.height(), fps, "bench"}));
  }
  return out;
}

// The frames of `n` sets, pre-encoded so that the agents' own work does not
// perturb timing: frames[set][camera].
std::vector<std::vector<std::string>> EncodeFrames(const testing::Rig& rig, double fps, int n,
                                                   int64_t t0, int64_t period_us) {
  std::mt19937 rng(11);
  std::vector<std::vector<std::string>> frames(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) {
    const auto truth = testing::ScriptedProbePose(rig, i / fps);
    for (size_t c = 0; c < rig.cameras.size(); ++c) {
      frames[static_cast<size_t>(i)].push_back(
          core::Encode(testing::ObserveFrame(rig, c, truth, i, t0 + i * period_us, 0.5, rng)));
    }
  }
  return frames;
}

// Sends one set per period from the agents; returns when each set was sent
// (steady clock, us).
std::vector<int64_t> SendFrames(const std::vector<std::vector<std::string>>& frames,
                                LatencyClients& clients, int64_t period_us) {
  std::vector<int64_t> sent_us(frames.size());
  const auto start = std::chrono::steady_clock::now();
  for (size_t i = 0; i < frames.size(); ++i) {
    for (size_t c = 0; c < clients.agents.size(); ++c) clients.agents[c]->Send(frames[i][c]);
    sent_us[i] = SteadyUs();
    std::this_thread::sleep_until(
        start + std::chrono::microseconds(static_cast<int64_t>(i + 1) * period_us));
  }
  return sent_us;
}

// The poses the live clients received, as server-side and end-to-end latency.
struct LatencySamples {
  std::vector<double> server_us;
  std::vector<double> end_to_end_us;
  size_t poses = 0;
};

LatencySamples CollectLatencies(LatencyClients& clients, const std::vector<int64_t>& sent_us,
                                int64_t t0, int64_t period_us) {
  LatencySamples out;
  const auto n = static_cast<int64_t>(sent_us.size());
  for (auto& client : clients.live) {
    while (auto m = client->NextTimed(0ms)) {
      if (m->first.find("\"type\":\"pose\"") == std::string::npos) continue;
      auto p = core::ParsePoseMessage(m->first);
      if (!p.ok()) continue;
      ++out.poses;
      out.server_us.push_back(static_cast<double>(p->latency_us));
      const int64_t i = (p->t_us - t0 + period_us / 2) / period_us;
      if (i >= 0 && i < n)
        out.end_to_end_us.push_back(
            static_cast<double>(m->second - sent_us[static_cast<size_t>(i)]));
    }
  }
  return out;
}

void PrintLatency(const server::StationServer& srv, const LatencySamples& samples, int cameras,
                  double fps, int clients, double seconds, int n, double cpu) {
  const auto stats = srv.tracking_stats();
  std::printf(
      "latency: %d cameras x %.0f Hz, %d live clients, %.1f s, %lld frames in, %lld poses out "
      "(%lld visible), %zu pose messages received, %lld dropped for slow clients\n",
      cameras, fps, clients, seconds, static_cast<long long>(stats.frames_in),
      static_cast<long long>(stats.poses_out), static_cast<long long>(stats.poses_visible),
      samples.poses, static_cast<long long>(srv.metrics().live_dropped.load()));
  std::printf(
      "  server-side (last frame of a set read -> pose handed to the clients' queues), from "
      "latency_us: p50 %.0f us, p99 %.0f us, max %.0f us\n",
      Quantile(samples.server_us, 0.5), Quantile(samples.server_us, 0.99),
      Quantile(samples.server_us, 1.0));
  std::printf(
      "  end to end (agents' send of the set -> each client's read, two loopback hops, "
      "client threads included): p50 %.0f us, p99 %.0f us\n",
      Quantile(samples.end_to_end_us, 0.5), Quantile(samples.end_to_end_us, 0.99));
  std::printf(
      "  process CPU (server + %d agents + %d clients in this process): %.1f us per camera-frame\n",
      cameras, clients, 1e6 * cpu / (static_cast<double>(n) * cameras));
}

// 1. Latency on loopback.
void LatencyBench(int cameras, double fps, int clients, double seconds) {
  testing::RigOptions o = testing::ServerRigOptions(cameras);
  o.spread_deg = 40;
  const auto rig = testing::MakeRig(o);
  server::StationServerOptions options;
  options.port = 0;
  options.agent_token = "bench-token-123456";
  options.tracking.sync.fps = fps;
  server::StationServer srv(testing::RigCalibration(rig), rig.tool, options);
  if (auto s = srv.Start(); !s.ok()) {
    std::fprintf(stderr, "bench: %s\n", s.error().message.c_str());
    return;
  }
  LatencyClients connected = ConnectClients(srv, rig, clients, fps, options.agent_token);
  std::this_thread::sleep_for(200ms);
  const int n = static_cast<int>(seconds * fps);
  const int64_t period_us = static_cast<int64_t>(1e6 / fps);
  const int64_t t0 = SystemUs();
  const auto frames = EncodeFrames(rig, fps, n, t0, period_us);
  const double cpu0 = CpuSeconds(RUSAGE_SELF);
  const auto sent_us = SendFrames(frames, connected, period_us);
  std::this_thread::sleep_for(300ms);
  const double cpu = CpuSeconds(RUSAGE_SELF) - cpu0;
  PrintLatency(srv, CollectLatencies(connected, sent_us, t0, period_us), cameras, fps, clients,
               seconds, n, cpu);
  srv.Stop();
}

// 2. Ingestion on one core: decode + validate + synchronise + pose + encode.
void IngestionBench(int cameras, int sets) {
  testing::RigOptions o = testing::ServerRigOptions(cameras);
  o.spread_deg = 40;
  const auto rig = testing::MakeRig(o);
  std::mt19937 rng(5);
  std::vector<std::string> texts;
  const int64_t period_us = 8333;
  for (int i = 0; i < sets; ++i) {
    const auto truth = testing::ScriptedProbePose(rig, i / 120.0);
    for (int c = 0; c < cameras; ++c) {
      texts.push_back(core::Encode(
          testing::ObserveFrame(rig, static_cast<size_t>(c), truth, i, i * period_us, 0.5, rng)));
    }
  }
  server::tracking::SynchroniserOptions so;
  so.fps = 120;
  server::tracking::Synchroniser sync(static_cast<size_t>(cameras), so);
  server::tracking::PoseEstimator estimator(rig.cameras, rig.tool);
  size_t bytes = 0, visible = 0;
  const double cpu0 = CpuSeconds(RUSAGE_THREAD);
  const auto start = std::chrono::steady_clock::now();
  for (size_t k = 0; k < texts.size(); ++k) {
    auto msg = core::ParseAgentMessage(texts[k]);
    auto& frame = std::get<core::FrameMessage>(*msg);
    const size_t cam = k % static_cast<size_t>(cameras);
    if (!core::ValidateFrameForImage(frame, 1920, 1080).ok()) continue;
    for (const auto& set :
         sync.Add(server::tracking::TimedFrame{cam, std::move(frame), SteadyUs()}, SteadyUs())) {
      const auto pose = estimator.Estimate(set);
      visible += pose.visible ? 1 : 0;
      bytes += core::Encode(pose).size();
    }
  }
  const double wall =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  const double cpu = CpuSeconds(RUSAGE_THREAD) - cpu0;
  const double frames = static_cast<double>(texts.size());
  std::printf(
      "ingestion (one thread: JSON decode, validation, synchroniser, undistort, triangulation, "
      "fit, "
      "filter, pose encode): %d cameras, %.0f frames, %zu visible poses, %zu bytes\n",
      cameras, frames, visible, bytes);
  std::printf("  %.0f frames/s wall, %.0f frames/s per CPU-second, %.2f us CPU per camera-frame\n",
              frames / wall, frames / cpu, 1e6 * cpu / frames);
}

// 3. Tip RMS against the noise floor.
void AccuracyBench(int cameras, double noise_px, int poses, int trials) {
  testing::RigOptions o = testing::ServerRigOptions(cameras);
  o.spread_deg = cameras > 2 ? 40 : 60;
  const auto rig = testing::MakeRig(o);
  server::tracking::PoseEstimatorOptions eo;
  eo.filter = false;  // the floor is for a single measurement
  server::tracking::PoseEstimator estimator(rig.cameras, rig.tool, eo);
  std::mt19937 rng(2025);
  double err2 = 0, floor2 = 0;
  int count = 0, invisible = 0;
  for (int p = 0; p < poses; ++p) {
    const auto truth = testing::ScriptedProbePose(rig, 8.0 * p / poses);
    const Eigen::Vector3d tip = truth * rig.tool.tip_in_tool;
    const double floor = testing::TipErrorFloorMm(rig.cameras, rig.tool, truth, noise_px);
    for (int t = 0; t < trials; ++t) {
      server::tracking::FrameSet set;
      for (size_t c = 0; c < rig.cameras.size(); ++c) {
        set.frames.push_back({c, testing::ObserveFrame(rig, c, truth, 0, 0, noise_px, rng), 0});
      }
      const auto pose = estimator.Estimate(set);
      if (!pose.visible) {
        ++invisible;
        continue;
      }
      err2 += (pose.tip - tip).squaredNorm();
      floor2 += floor * floor;
      ++count;
    }
  }
  const double rms = std::sqrt(err2 / count), floor = std::sqrt(floor2 / count);
  std::printf(
      "accuracy: %d cameras, exact calibration, %.2f px noise, %d poses x %d trials (%d "
      "invisible): "
      "tip RMS %.4f mm, Cramer-Rao floor %.4f mm, ratio %.3f (target <= 1.10)\n",
      cameras, noise_px, poses, trials, invisible, rms, floor, rms / floor);
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"station-server benchmark"};
  int cameras = 4, clients = 50;
  double fps = 120, seconds = 5;
  app.add_option("--cameras", cameras)->capture_default_str();
  app.add_option("--fps", fps)->capture_default_str();
  app.add_option("--clients", clients)->capture_default_str();
  app.add_option("--seconds", seconds)->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  spdlog::set_level(spdlog::level::warn);
  std::printf("hardware threads: %u\n", std::thread::hardware_concurrency());
  AccuracyBench(2, 0.5, 40, 50);
  AccuracyBench(4, 0.5, 40, 50);
  IngestionBench(cameras, 20000);
  LatencyBench(cameras, fps, clients, seconds);
  return 0;
}
