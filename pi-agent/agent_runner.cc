// The agent's capture -> segment -> stamp -> send/record loop.
#include "pi-agent/agent_runner.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <nlohmann/json.hpp>
#include <vector>

#include "core/io/file_io.h"
#include "pi-agent/jsonl_writer.h"
#include "pi-agent/preview.h"

namespace station::agent {
namespace {

core::Result<MarkerConfig> LoadMarkerConfig(const std::string& path) {
  if (path.empty()) return DefaultMarkerConfig();
  auto text = core::ReadTextFile(path);
  if (!text.ok()) return text.error();
  return ParseMarkerConfig(*text, path);
}

}  // namespace

std::string AgentStats::ToJson() const {
  const auto round3 = [](double x) { return std::round(x * 1000.0) / 1000.0; };
  return nlohmann::json{{"frames", frames},
                        {"segment_ms_mean", round3(segment_ms_mean)},
                        {"segment_ms_p99", round3(segment_ms_p99)},
                        {"fps", round3(fps)}}
      .dump();
}

core::Result<AgentStats> RunAgent(const AgentOptions& options, const std::atomic<bool>& stop) {
  STATION_RETURN_IF_ERROR(options.segment_options.Validate());
  if (options.pace != "auto" && options.pace != "on" && options.pace != "off") {
    return core::Fail("--pace: expected on, off or auto, got '" + options.pace + "'");
  }
  if (options.camera.empty()) return core::Fail("--camera: must not be empty");
  auto config = LoadMarkerConfig(options.config);
  if (!config.ok()) return config.error();
  Segmenter segmenter(*config, options.segment_options);

  SourceOptions source_options = options.source_options;
  source_options.camera = options.camera;
  source_options.paced =
      options.pace == "on" || (options.pace == "auto" && !options.server.empty());
  auto source = OpenFrameSource(options.source, source_options);
  if (!source.ok()) return source.error();
  spdlog::info("source: {}", (*source)->Describe());

  std::unique_ptr<JsonlWriter> out;
  if (!options.out.empty()) {
    auto writer = JsonlWriter::Open(options.out);
    if (!writer.ok()) return writer.error();
    out = std::move(*writer);
  }

  std::unique_ptr<WsClient> client;
  if (!options.server.empty()) {
    WsClientOptions wo;
    wo.url = options.server;
    wo.token = options.token;
    wo.hello = core::HelloMessage{options.camera, (*source)->width(), (*source)->height(),
                                  (*source)->fps(), "pi-agent/1.0"};
    wo.connect_timeout =
        std::chrono::milliseconds(static_cast<int64_t>(options.connect_timeout_s * 1000));
    wo.max_retries = options.max_retries;
    wo.max_queued_frames = options.queue_frames;
    client = std::make_unique<WsClient>(wo, [&segmenter](const core::ConfigMessage& m) {
      // A partial update: only the markers and fields named change.
      auto updated = MarkerConfigFromJson(m.body, "server config", segmenter.config());
      if (!updated.ok()) {
        spdlog::warn("ignoring server config: {}", updated.error().message);
        return;
      }
      if (auto st = segmenter.UpdateConfig(*updated); !st.ok()) {
        spdlog::warn("ignoring server config: {}", st.error().message);
        return;
      }
      spdlog::info("marker thresholds updated by the server");
    });
    STATION_RETURN_IF_ERROR(client->Start());
  }

  // Without a server, stamp frames with the system clock (microseconds
  // since the Unix epoch), fixed once so that stamps stay monotonic.
  const int64_t system_minus_monotonic = std::chrono::duration_cast<std::chrono::microseconds>(
                                             std::chrono::system_clock::now().time_since_epoch())
                                             .count() -
                                         MonotonicMicros();

  std::vector<double> segment_ms;
  const auto started = std::chrono::steady_clock::now();
  std::string failure;
  while (!stop.load()) {
    if (client && client->gave_up()) {
      failure = "cannot reach the server: " + client->last_error();
      break;
    }
    if (options.max_frames > 0 && static_cast<int64_t>(segment_ms.size()) >= options.max_frames)
      break;
    auto next = (*source)->Next();
    if (!next.ok()) {
      failure = next.error().message;
      break;
    }
    if (!next->has_value()) break;  // end of a file, folder or finite sim
    const Frame& frame = **next;
    const auto t0 = std::chrono::steady_clock::now();
    Segmentation seg = segmenter.Segment(frame.bgr);
    const auto t1 = std::chrono::steady_clock::now();
    segment_ms.push_back(std::chrono::duration<double, std::milli>(t1 - t0).count());

    core::FrameMessage message;
    message.camera = options.camera;
    message.seq = frame.index;
    message.t_us =
        client ? client->ServerTimeUs(frame.capture_us) : frame.capture_us + system_minus_monotonic;
    message.markers = std::move(seg.markers);
    const std::string text = core::Encode(message);
    if (out) {
      if (auto st = out->Write(text); !st.ok()) {
        failure = st.error().message;
        break;
      }
    }
    if (client) {
      client->SendFrame(text);
      if (options.preview_every > 0 && frame.index % options.preview_every == 0) {
        std::string preview =
            EncodePreviewMessage(options.camera, frame.index, frame.bgr, seg, segmenter.config());
        if (!preview.empty()) client->SendPreview(std::move(preview));
      }
    }
  }
  const double elapsed_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  if (client) {
    client->Stop(std::chrono::milliseconds(2000));
    const auto ws = client->stats();
    spdlog::info("sent {} frames, dropped {}, {} connection(s)", ws.frames_sent, ws.frames_dropped,
                 ws.connections);
  }
  if (out) {
    if (auto st = out->Commit(); !st.ok() && failure.empty()) failure = st.error().message;
  }
  if (!failure.empty()) return core::Fail(failure);

  AgentStats stats;
  stats.frames = static_cast<int64_t>(segment_ms.size());
  if (!segment_ms.empty()) {
    double sum = 0;
    for (double ms : segment_ms) sum += ms;
    stats.segment_ms_mean = sum / static_cast<double>(segment_ms.size());
    std::vector<double> sorted = segment_ms;
    std::sort(sorted.begin(), sorted.end());
    // Nearest-rank 99th percentile.
    const auto rank = static_cast<size_t>(std::ceil(0.99 * static_cast<double>(sorted.size())));
    stats.segment_ms_p99 = sorted[std::max<size_t>(rank, 1) - 1];
    stats.fps = elapsed_s > 0 ? static_cast<double>(stats.frames) / elapsed_s : 0;
  }
  return stats;
}

}  // namespace station::agent
