// The agent's capture -> segment -> stamp -> send/record loop.
#include "pi-agent/agent_runner.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <deque>
#include <mutex>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <thread>
#include <vector>

#include "core/agent_reply.h"
#include "core/io/clock.h"
#include "core/io/file_io.h"
#include "pi-agent/config_store.h"
#include "pi-agent/jsonl_writer.h"
#include "pi-agent/preview.h"

namespace station::agent {

std::string AgentStats::ToJson() const {
  const auto round3 = [](double x) { return std::round(x * 1000.0) / 1000.0; };
  return nlohmann::json{{"frames", frames},
                        {"segment_ms_mean", round3(segment_ms_mean)},
                        {"segment_ms_p99", round3(segment_ms_p99)},
                        {"fps", round3(fps)}}
      .dump();
}

namespace {

core::Status CheckOptions(const AgentOptions& options) {
  STATION_RETURN_IF_ERROR(options.segment_options.Validate());
  if (options.pace != "auto" && options.pace != "on" && options.pace != "off") {
    return core::Fail("--pace: expected on, off or auto, got '" + options.pace + "'");
  }
  if (options.camera.empty()) return core::Fail("--camera: must not be empty");
  return core::OkStatus();
}

core::Result<std::unique_ptr<FrameSource>> OpenSource(const AgentOptions& options) {
  SourceOptions source_options = options.source_options;
  source_options.camera = options.camera;
  source_options.paced =
      options.pace == "on" || (options.pace == "auto" && !options.server.empty());
  auto source = OpenFrameSource(options.source, source_options);
  if (!source.ok()) return source.error();
  spdlog::info("source: {}", (*source)->Describe());
  return source;
}

// The segmenter's options, with the lens from --intrinsics where given:
// calibrated at the source's frame size, since intrinsics hold for one.
core::Result<SegmentOptions> SegmentOptionsFor(const AgentOptions& options,
                                               const FrameSource& source) {
  SegmentOptions segment = options.segment_options;
  if (options.intrinsics.empty()) return segment;
  auto file = core::LoadCameraIntrinsics(options.intrinsics);
  if (!file.ok()) return file.error();
  const core::Intrinsics& lens = file->intrinsics;
  const auto size = [](int w, int h) { return std::to_string(w) + "x" + std::to_string(h); };
  if (lens.width != source.width() || lens.height != source.height()) {
    return core::Fail("--intrinsics " + options.intrinsics + ": calibrated at " +
                      size(lens.width, lens.height) + ", but the source's frames are " +
                      size(source.width(), source.height()));
  }
  spdlog::info("lens: {} ({}), for markers cut from a region of their hue", options.intrinsics,
               file->name);
  segment.lens = lens;
  return segment;
}

// What the segmenter uses for a config: compressed frames loosen the shape
// limits (docs/pi-agent.md), on top of what the file and the server say.
MarkerConfig Effective(const MarkerConfig& config, bool compressed) {
  return compressed ? ForCompressedFrames(config) : config;
}

// The server's `config` message (a partial update): validated in full, saved,
// then used. Answers the config in force, or an `error` naming the field
// (the segmenter keeps the old config).
std::string ApplyServerConfig(const core::ConfigMessage& m, MarkerConfigStore& store,
                              Segmenter& segmenter, bool compressed, const std::string& camera) {
  std::string request;
  if (auto it = m.body.find("request"); it != m.body.end() && it->is_string()) request = *it;
  auto applied = store.Apply(m.body);
  core::Status st = applied.ok() ? segmenter.UpdateConfig(Effective(*applied, compressed))
                                 : core::Status(applied.error());
  if (!st.ok()) {
    spdlog::warn("rejected the server's config: {}", st.error().message);
    return core::Encode(core::AgentErrorMessage{st.error().message, request});
  }
  spdlog::info("marker thresholds updated by the server{}",
               store.persisted() ? " and saved to " + store.path() : " (not saved: no --config)");
  return core::Encode(
      core::AgentConfigMessage{camera, request, store.persisted(), ToJson(*applied)});
}

// Still requests (board captures): the network thread files them, the
// capture loop hands over the next full-resolution frame, and the
// uploader's thread encodes it as PNG and posts it to the path the server
// named, so neither the link nor the capture waits. Failures are logged.
class StillUploader {
 public:
  StillUploader(WsUrl server, std::string token, TlsVerify tls)
      : server_(std::move(server)),
        token_(std::move(token)),
        tls_(std::move(tls)),
        thread_([this] { Run(); }) {}
  ~StillUploader() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      quit_ = true;
    }
    wake_.notify_all();
    thread_.join();
  }
  StillUploader(const StillUploader&) = delete;
  StillUploader& operator=(const StillUploader&) = delete;

  // Network thread. The path is the server's; only a plain /api/ path is taken.
  void Request(const core::StillRequestMessage& m) {
    const bool plain = m.upload.rfind("/api/", 0) == 0 &&
                       m.upload.find("..") == std::string::npos &&
                       std::all_of(m.upload.begin(), m.upload.end(), [](unsigned char c) {
                         return std::isalnum(c) || c == '/' || c == '_' || c == '-' || c == '.';
                       });
    if (!plain) {
      spdlog::warn("ignoring a still request with upload path '{}'", m.upload);
      return;
    }
    std::lock_guard<std::mutex> lock(mu_);
    if (requested_.size() + ready_.size() >= kMaxPending) {
      spdlog::warn("still request for capture '{}' dropped: {} already waiting", m.capture,
                   kMaxPending);
      return;
    }
    requested_.push_back(m.upload);
    wanted_ = true;
  }

  // Capture thread: a copy of the frame for every waiting request.
  void Offer(const Frame& frame) {
    if (!wanted_.load(std::memory_order_relaxed)) return;
    const cv::Mat copy = frame.bgr.clone();
    {
      std::lock_guard<std::mutex> lock(mu_);
      for (auto& path : requested_) ready_.emplace_back(std::move(path), copy);
      requested_.clear();
      wanted_ = false;
    }
    wake_.notify_all();
  }

 private:
  static constexpr size_t kMaxPending = 4;
  static constexpr std::chrono::milliseconds kTimeout{10000};

  void Run() {
    std::unique_lock<std::mutex> lock(mu_);
    while (true) {
      wake_.wait(lock, [this] { return quit_ || !ready_.empty(); });
      if (quit_) return;
      auto [path, image] = std::move(ready_.front());
      ready_.pop_front();
      lock.unlock();
      Upload(path, image);
      lock.lock();
    }
  }

  void Upload(const std::string& path, const cv::Mat& image) {
    std::vector<uchar> png;
    if (!cv::imencode(".png", image, png)) {
      spdlog::error("still for {}: PNG encoding failed", path);
      return;
    }
    auto sent = HttpPost(server_, token_, path, "image/png", std::string(png.begin(), png.end()),
                         kTimeout, tls_);
    if (!sent.ok()) {
      spdlog::error("still upload failed: {}", sent.error().message);
    } else if (sent->status != 201) {
      spdlog::error("still upload to {} refused: HTTP {} {}", path, sent->status, sent->body);
    } else {
      spdlog::info("still {}x{} ({} bytes) uploaded to {}", image.cols, image.rows, png.size(),
                   path);
    }
  }

  WsUrl server_;
  std::string token_;
  TlsVerify tls_;
  std::mutex mu_;
  std::condition_variable wake_;
  std::deque<std::string> requested_;                  // upload paths waiting for a frame
  std::deque<std::pair<std::string, cv::Mat>> ready_;  // frames waiting for their upload
  std::atomic<bool> wanted_{false};
  bool quit_ = false;
  std::thread thread_;  // last: started once the rest is built
};

// Connects to options.server (null without one).
core::Result<std::unique_ptr<WsClient>> StartClient(const AgentOptions& options,
                                                    const FrameSource& source, Segmenter& segmenter,
                                                    MarkerConfigStore& store,
                                                    StillUploader* stills) {
  if (options.server.empty()) return std::unique_ptr<WsClient>();
  WsClientOptions wo;
  wo.url = options.server;
  wo.token = options.token;
  wo.tls = options.tls;
  wo.hello = core::HelloMessage{options.camera, source.width(), source.height(),
                                source.fps(),   "pi-agent/1.0", source.timestamp_source()};
  wo.connect_timeout =
      std::chrono::milliseconds(static_cast<int64_t>(options.connect_timeout_s * 1000));
  wo.max_retries = options.max_retries;
  wo.max_queued_frames = options.queue_frames;
  // The server learns the config in force on every connection.
  wo.after_hello = [&store, camera = options.camera] {
    return core::Encode(
        core::AgentConfigMessage{camera, "", store.persisted(), ToJson(store.config())});
  };
  const bool compressed = source.compressed();
  auto client = std::make_unique<WsClient>(
      wo,
      [&store, &segmenter, compressed, camera = options.camera](const core::ConfigMessage& m) {
        return ApplyServerConfig(m, store, segmenter, compressed, camera);
      },
      [stills](const core::StillRequestMessage& m) { stills->Request(m); });
  STATION_RETURN_IF_ERROR(client->Start());
  return client;
}

// What the capture loop works with; the client and recording may be null.
struct AgentLoop {
  AgentLoop(const AgentOptions& o, FrameSource& frames, Segmenter& seg, WsClient* ws,
            JsonlWriter* recording, StillUploader* still_uploader)
      : options(o),
        source(frames),
        segmenter(seg),
        client(ws),
        out(recording),
        stills(still_uploader) {}

  const AgentOptions& options;
  FrameSource& source;
  Segmenter& segmenter;
  WsClient* client;
  JsonlWriter* out;
  StillUploader* stills;
  // Without a server, frames are stamped with the system clock
  // (microseconds since the Unix epoch), fixed once so that stamps stay
  // monotonic.
  int64_t system_minus_steady_us = core::SystemNowUs() - core::SteadyNowUs();
  std::vector<double> segment_ms;
};

// Segments, stamps, records and sends one frame; a failure ends the run.
core::Status ProcessFrame(const Frame& frame, AgentLoop& loop) {
  if (loop.stills) loop.stills->Offer(frame);
  const auto t0 = std::chrono::steady_clock::now();
  Segmentation seg = loop.segmenter.Segment(frame.bgr);
  loop.segment_ms.push_back(core::MsSince(t0));

  core::FrameMessage message;
  message.camera = loop.options.camera;
  message.seq = frame.index;
  message.t_us = loop.client ? loop.client->ServerTimeUs(frame.capture_us)
                             : frame.capture_us + loop.system_minus_steady_us;
  message.markers = std::move(seg.markers);
  const std::string text = core::Encode(message);
  if (loop.out) STATION_RETURN_IF_ERROR(loop.out->Write(text));
  if (loop.client) {
    loop.client->SendFrame(text);
    const int every = loop.options.preview_every;
    if (every > 0 && frame.index % every == 0) {
      std::string preview = EncodePreviewMessage(loop.options.camera, frame.index, frame.bgr, seg,
                                                 loop.segmenter.config());
      if (!preview.empty()) loop.client->SendPreview(std::move(preview));
    }
  }
  return core::OkStatus();
}

// Runs frames until the source ends, max_frames or `stop`; the failure that
// ended the run, or empty.
std::string RunLoop(AgentLoop& loop, const std::atomic<bool>& stop) {
  while (!stop.load()) {
    if (loop.client && loop.client->gave_up()) {
      return "cannot reach the server: " + loop.client->last_error();
    }
    const int64_t max_frames = loop.options.max_frames;
    if (max_frames > 0 && static_cast<int64_t>(loop.segment_ms.size()) >= max_frames) break;
    auto next = loop.source.Next();
    if (!next.ok()) return next.error().message;
    if (!next->has_value()) break;  // end of a file, folder or finite sim
    if (auto st = ProcessFrame(**next, loop); !st.ok()) return st.error().message;
  }
  return {};
}

AgentStats Summarise(const std::vector<double>& segment_ms, double elapsed_s) {
  AgentStats stats;
  stats.frames = static_cast<int64_t>(segment_ms.size());
  if (segment_ms.empty()) return stats;
  double sum = 0;
  for (double ms : segment_ms) sum += ms;
  stats.segment_ms_mean = sum / static_cast<double>(segment_ms.size());
  std::vector<double> sorted = segment_ms;
  std::sort(sorted.begin(), sorted.end());
  // Nearest-rank 99th percentile.
  const auto rank = static_cast<size_t>(std::ceil(0.99 * static_cast<double>(sorted.size())));
  stats.segment_ms_p99 = sorted[std::max<size_t>(rank, 1) - 1];
  stats.fps = elapsed_s > 0 ? static_cast<double>(stats.frames) / elapsed_s : 0;
  return stats;
}

}  // namespace

core::Result<AgentStats> RunAgent(const AgentOptions& options, const std::atomic<bool>& stop) {
  STATION_RETURN_IF_ERROR(CheckOptions(options));
  auto store = MarkerConfigStore::Open(options.config);
  if (!store.ok()) return store.error();
  auto source = OpenSource(options);
  if (!source.ok()) return source.error();
  // JPEG's half-resolution chroma makes rims ragged (docs/pi-agent.md).
  const bool compressed = (*source)->compressed();
  auto segment_options = SegmentOptionsFor(options, **source);
  if (!segment_options.ok()) return segment_options.error();
  Segmenter segmenter(Effective(store->config(), compressed), *segment_options);
  if (compressed) {
    spdlog::info(
        "compressed frames: shape limits loosened (max_edge_error >= 2, "
        "min_circularity <= 0.88)");
  }
  std::unique_ptr<JsonlWriter> out;
  if (!options.out.empty()) {
    auto writer = JsonlWriter::Open(options.out);
    if (!writer.ok()) return writer.error();
    out = std::move(*writer);
  }
  // Declared before the client, which calls it: destroyed after it.
  std::unique_ptr<StillUploader> stills;
  if (!options.server.empty()) {
    auto url = ParseWsUrl(options.server);
    if (!url.ok()) return url.error();
    stills = std::make_unique<StillUploader>(*url, options.token, options.tls);
  }
  auto client = StartClient(options, **source, segmenter, *store, stills.get());
  if (!client.ok()) return client.error();

  AgentLoop loop(options, **source, segmenter, client->get(), out.get(), stills.get());
  const auto started = std::chrono::steady_clock::now();
  std::string failure = RunLoop(loop, stop);
  const double elapsed_s = core::MsSince(started) / 1000.0;
  if (*client) {
    (*client)->Stop(std::chrono::milliseconds(2000));
    const auto ws = (*client)->stats();
    spdlog::info("sent {} frames, dropped {}, {} connection(s)", ws.frames_sent, ws.frames_dropped,
                 ws.connections);
  }
  if (out) {
    if (auto st = out->Commit(); !st.ok() && failure.empty()) failure = st.error().message;
  }
  if (!failure.empty()) return core::Fail(failure);
  return Summarise(loop.segment_ms, elapsed_s);
}

}  // namespace station::agent
