// pi-agent: segments coloured markers in camera frames and streams their
// centroids to the station server (spec sections 1 and 5).
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include <CLI/CLI.hpp>
#include <csignal>
#include <cstdio>
#include <cstdlib>

#include "pi-agent/agent_runner.h"

namespace {

std::atomic<bool> g_stop{false};

constexpr const char* kSourceHelp =
    "where frames come from (docs/pi-agent.md, Sources):\n"
    "  rpicam:[key=value,...]  Raspberry Pi camera (libcamera, through rpicam-vid; also\n"
    "      libcamera:): camera=N width=W (multiple of 64) height=H fps=F settle=S (1.0)\n"
    "      lock=on|off (exposure, gain, white balance, focus; on) command=PATH tuning=FILE\n"
    "      frame_bytes=N\n"
    "  v4l2:/dev/videoN[,key=value,...], /dev/videoN or N  USB camera (V4L2):\n"
    "      width=W height=H fps=F format=auto|mjpeg|yuyv (auto: YUYV if it reaches the\n"
    "      size and rate, else MJPEG) settle=S lock=on|off buffers=N\n"
    "  a video file, a folder of .png/.jpg images, or sim:[key=value,...] (synthetic)\n"
    "  width/height/fps keys default to --width/--height/--fps";

extern "C" void OnSignal(int) { g_stop.store(true); }

void AddOptions(CLI::App& app, station::agent::AgentOptions& o, std::string& log_level) {
  app.add_option("--server", o.server,
                 "server, ws://HOST:PORT or wss://HOST:PORT (path /ws/agent); without it frames "
                 "are only recorded");
  app.add_option("--ca", o.tls.ca_file,
                 "wss://: trust the server certificate issued by this PEM CA (or the server's "
                 "own certificate file)");
  app.add_option("--pin", o.tls.pin_sha256,
                 "wss://: trust only the server certificate with this SHA-256 fingerprint (as "
                 "station-server prints it)");
  app.add_option("--camera", o.camera, "camera name in the calibration (sent in hello and frames)")
      ->capture_default_str();
  app.add_option("--source", o.source, kSourceHelp)->required();
  app.add_option("--out", o.out, "write every frame message to this JSONL recording");
  app.add_flag(
      "--stats", o.stats,
      "print {\"frames\",\"segment_ms_mean\",\"segment_ms_p99\",\"fps\"} on stdout at exit");
  app.add_option("--token", o.token, "agent token (default: env STATION_AGENT_TOKEN)");
  app.add_option("--config", o.config, "marker thresholds JSON (see docs/pi-agent.md)");
  app.add_option("--intrinsics", o.intrinsics,
                 "this camera's .cam.json (calib intrinsics), at the source's frame size: "
                 "markers half over a region of their hue are placed through the lens");
  app.add_option("--width", o.source_options.width, "camera capture width (rpicam:, v4l2:)");
  app.add_option("--height", o.source_options.height, "camera capture height (rpicam:, v4l2:)");
  app.add_option("--fps", o.source_options.fps,
                 "camera frame rate (rpicam:, v4l2:), or image folder rate");
  app.add_option("--pace", o.pace,
                 "deliver file/folder/sim frames at their fps: on, off, auto (on with --server)")
      ->capture_default_str();
  app.add_option("--max-frames", o.max_frames, "stop after N frames (0: at the end of the source)");
  app.add_option("--preview-every", o.preview_every,
                 "send a JPEG preview every N frames (0: never)");
  app.add_option("--coarse-step", o.segment_options.coarse_step, "first-pass sampling step, 1..8")
      ->capture_default_str();
  app.add_option("--connect-timeout", o.connect_timeout_s,
                 "seconds for TCP connect + WebSocket handshake")
      ->capture_default_str()
      ->check(CLI::Range(0.05, 600.0));
  app.add_option("--max-retries", o.max_retries,
                 "give up after N failed connection attempts in a row (-1: never)")
      ->capture_default_str();
  app.add_option("--queue", o.queue_frames,
                 "frames queued while the link stalls before the oldest drop")
      ->capture_default_str()
      ->check(CLI::Range(1, 100000));
  app.add_option("--log-level", log_level, "trace, debug, info, warn, error, off")
      ->capture_default_str();
}

// The token from the environment unless given; a warning when streaming
// without one.
void ResolveToken(station::agent::AgentOptions& o) {
  if (o.token.empty()) {
    if (const char* env = std::getenv("STATION_AGENT_TOKEN")) o.token = env;
  }
  if (!o.server.empty() && o.token.empty())
    spdlog::warn("no agent token (--token or STATION_AGENT_TOKEN); the server will refuse");
}

}  // namespace

int main(int argc, char** argv) {
  // Logs go to stderr: stdout carries only the --stats line.
  spdlog::set_default_logger(spdlog::stderr_color_mt("pi-agent"));
  station::agent::AgentOptions o;
  std::string log_level = "info";
  CLI::App app{
      "pi-agent: one-pass colour-marker segmentation and the centroid stream to station-server"};
  AddOptions(app, o, log_level);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  spdlog::set_level(spdlog::level::from_str(log_level));
  ResolveToken(o);

  std::signal(SIGINT, OnSignal);
  std::signal(SIGTERM, OnSignal);
  std::signal(SIGPIPE, SIG_IGN);
  try {
    auto stats = station::agent::RunAgent(o, g_stop);
    if (!stats.ok()) {
      std::fprintf(stderr, "pi-agent: error: %s\n", stats.error().message.c_str());
      return 1;
    }
    if (o.stats) std::printf("%s\n", stats->ToJson().c_str());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "pi-agent: internal error: %s\n", e.what());
    return 3;
  }
  return 0;
}
