// The station server: wiring of listener, hub, pipeline, routes and timers,
// and graceful shutdown.
#include "server/station_server.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <boost/asio/executor_work_guard.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/thread_pool.hpp>
#include <chrono>
#include <mutex>
#include <thread>
#include <vector>

#include "core/io/clock.h"
#include "server/net/http_session.h"
#include "server/net/hub.h"
#include "server/net/server_context.h"
#include "server/net/static_files.h"

namespace station::server {

using net::CameraRegistry;
using net::ErrorResponse;
using net::HttpRequest;
using net::HttpResponse;
using net::Hub;
using net::JsonResponse;
using net::Listener;
using net::Metrics;
using net::Router;
using net::ServerContext;
using net::StaticFiles;
using tracking::FrameSet;
using tracking::TrackingPipeline;
using tracking::TrackingPipelineStats;

namespace asio = boost::asio;

struct StationServer::Impl {
  Impl(core::Calibration calibration, core::ToolDefinition tool, StationServerOptions opts)
      : options(std::move(opts)),
        registry(calibration.cameras),
        hub(calibration.cameras.size()),
        files(options.web_root),
        pipeline(
            calibration.cameras, std::move(tool), options.tracking,
            [this](core::PoseMessage pose, const FrameSet& set) { OnPose(std::move(pose), set); }),
        workers(static_cast<size_t>(options.worker_threads)),
        work(asio::make_work_guard(ioc)),
        cameras_timer(ioc) {
    context.options = {.agent_token = options.agent_token,
                       .max_request_body_bytes = options.max_request_body_bytes,
                       .live_queue_capacity = options.live_queue_capacity,
                       .live_send_buffer_bytes = options.live_send_buffer_bytes,
                       .ping_period_ms = options.ping_period_ms};
    context.registry = &registry;
    context.pipeline = &pipeline;
    context.hub = &hub;
    context.metrics = &metrics;
    context.router = &router;
    context.files = &files;
    context.run_blocking = [this](std::function<void()> task) {
      asio::post(workers, std::move(task));
    };
    context.cameras_message = [this] { return core::Encode(registry.Status(core::SteadyNowUs())); };
    AddBuiltinRoutes();
  }

  void OnPose(core::PoseMessage pose, const FrameSet& set) {
    const int64_t start_us = core::SteadyNowUs();
    pose.latency_us = set.last_receipt_us > 0 ? start_us - set.last_receipt_us : 0;
    auto text = std::make_shared<const std::string>(core::Encode(pose));
    hub.Broadcast(text, /*droppable=*/true);
    if (set.last_receipt_us > 0)
      metrics.ObserveLatencyUs(core::SteadyNowUs() - set.last_receipt_us);
    for (const auto& observer : observers) observer(pose);
  }

  void StartIoThreads() {
    for (int i = 0; i < options.io_threads; ++i) {
      threads.emplace_back([this] {
        // The connection boundary of last resort: handlers report errors by
        // error_code, so anything thrown here is a bug; log it and keep serving.
        for (;;) {
          try {
            ioc.run();
            return;
          } catch (const std::exception& e) {
            spdlog::error("server: unexpected exception on an I/O thread: {}", e.what());
          }
        }
      });
    }
  }

  void ScheduleCameras() {
    cameras_timer.expires_after(std::chrono::milliseconds(options.cameras_period_ms));
    cameras_timer.async_wait([this](const boost::system::error_code& ec) {
      if (ec || stopping.load()) return;
      hub.Broadcast(std::make_shared<const std::string>(context.cameras_message()), false);
      ScheduleCameras();
    });
  }

  nlohmann::json CamerasJson() const {
    const int64_t now_us = core::SteadyNowUs();
    const auto status = registry.Status(now_us);
    nlohmann::json out = nlohmann::json::array();
    for (size_t i = 0; i < status.cameras.size(); ++i) {
      const auto& c = registry.cameras()[i];
      const auto& s = status.cameras[i];
      const bool preview = registry.HasPreview(i, now_us);
      // The `cameras` message's entry plus the calibration.
      nlohmann::json entry = core::CameraStatusToJson(s);
      entry["calibration_card"] = options.calibration_card;
      entry["preview_url"] = preview ? nlohmann::json("/api/cameras/" + c.name() + "/preview.jpg")
                                     : nlohmann::json(nullptr);
      entry["width"] = c.width();
      entry["height"] = c.height();
      entry["model"] = c.has_model() ? "pinhole" : "dlt";
      entry["rms_px"] = c.rms_px();
      out.push_back(std::move(entry));
    }
    return out;
  }

  void AddBuiltinRoutes() {
    router.Add("GET", "/api/health", [this](const HttpRequest&) {
      const auto status = registry.Status(core::SteadyNowUs());
      int connected = 0;
      for (const auto& c : status.cameras) connected += c.connected ? 1 : 0;
      return JsonResponse(
          {{"status", "ok"},
           {"uptime_s", static_cast<double>(core::SteadyNowUs() - started_us) * 1e-6},
           {"cameras", status.cameras.size()},
           {"cameras_connected", connected},
           {"live_clients", metrics.live_clients.load()},
           {"poses_out", pipeline.stats().poses_out}});
    });
    router.Add("GET", "/api/cameras",
               [this](const HttpRequest&) { return JsonResponse(CamerasJson()); });
    router.Add("GET", "/api/cameras/{name}/preview.jpg", [this](const HttpRequest& r) {
      const std::string& name = r.params.at("name");
      const auto index = registry.IndexOf(name);
      if (!index) return ErrorResponse(core::NotFound("unknown camera '" + name + "'"));
      auto jpeg = registry.Preview(*index, core::SteadyNowUs());
      if (!jpeg) {
        return ErrorResponse(core::NotFound("no recent preview from camera '" + name +
                                            "' (start its agent with --preview-every N)"));
      }
      HttpResponse response;
      response.content_type = "image/jpeg";
      response.body = std::move(*jpeg);
      response.headers.emplace_back("Cache-Control", "no-store");
      return response;
    });
    router.Add("GET", "/metrics", [this](const HttpRequest&) {
      Metrics::Extra extra;
      for (const auto& c : registry.Status(core::SteadyNowUs()).cameras)
        extra.frames_dropped_at_agents += c.dropped_frames;
      extra.pipeline = pipeline.stats();
      HttpResponse r;
      r.content_type = "text/plain; version=0.0.4; charset=utf-8";
      r.body = metrics.RenderPrometheus(extra);
      return r;
    });
  }

  StationServerOptions options;
  CameraRegistry registry;
  Hub hub;
  Metrics metrics;
  Router router;
  StaticFiles files;
  std::vector<PoseObserver> observers;
  ServerContext context;
  TrackingPipeline pipeline;
  asio::thread_pool workers;
  // Declared after everything the sessions reference, so it is destroyed
  // (with any session it still holds) before them.
  asio::io_context ioc;
  asio::executor_work_guard<asio::io_context::executor_type> work;
  asio::steady_timer cameras_timer;
  std::shared_ptr<Listener> listener;
  std::vector<std::thread> threads;
  std::atomic<bool> started{false};
  std::atomic<bool> stopping{false};
  int64_t started_us = core::SteadyNowUs();
  std::vector<size_t> fed_cameras;  // cameras marked live by FeedFrame
  std::mutex feed_mutex;
};

StationServer::StationServer(core::Calibration calibration, core::ToolDefinition tool,
                             StationServerOptions options) {
  STATION_CHECK(!calibration.cameras.empty(), "station server: the calibration has no cameras");
  const auto status = options.Validate();
  STATION_CHECK(status.ok(), status.ok() ? std::string() : status.error().message);
  impl_ = std::make_unique<Impl>(std::move(calibration), std::move(tool), std::move(options));
}

StationServer::~StationServer() { Stop(); }

Router& StationServer::router() { return impl_->router; }

void StationServer::AddPoseObserver(PoseObserver observer) {
  STATION_CHECK(!impl_->started.load(), "pose observers are added before Start()");
  impl_->observers.push_back(std::move(observer));
}

void StationServer::SetLiveMessageHandler(LiveMessageHandler handler) {
  STATION_CHECK(!impl_->started.load(), "the live message handler is set before Start()");
  impl_->context.on_live_message = std::move(handler);
}

void StationServer::SetViewProvider(std::shared_ptr<const ViewProvider> provider) {
  STATION_CHECK(!impl_->started.load(), "the view provider is set before Start()");
  STATION_CHECK(provider != nullptr, "view provider must not be null");
  RegisterViewRoutes(impl_->router, std::move(provider));
}

core::Status StationServer::Start() {
  STATION_CHECK(!impl_->started.load(), "station server started twice");
  impl_->listener = std::make_shared<Listener>(impl_->ioc, impl_->context);
  STATION_RETURN_IF_ERROR(impl_->listener->Open(impl_->options.bind_address, impl_->options.port));
  impl_->started = true;
  impl_->started_us = core::SteadyNowUs();
  impl_->pipeline.Start();
  impl_->listener->Run();
  impl_->ScheduleCameras();
  impl_->StartIoThreads();
  spdlog::info("station-server listening on http://{}:{}/", impl_->options.bind_address, port());
  return core::OkStatus();
}

void StationServer::Stop() {
  Impl& s = *impl_;
  if (!s.started.load() || s.stopping.exchange(true)) return;
  spdlog::info("station-server: shutting down");
  // 1. Stop accepting. 2. Close frames to every connection (agents first, so
  // no frame arrives after the pipeline drained). 3. Drain the pipeline; its
  // last poses still go out to clients that have not closed yet. 4. Wait for
  // the connections to finish, then stop the I/O threads.
  s.listener->Stop();
  s.hub.CloseAll();
  s.pipeline.Stop();
  asio::post(s.ioc, [&s] { s.cameras_timer.cancel(); });
  s.work.reset();
  const int64_t deadline_us = core::SteadyNowUs() + s.options.shutdown_timeout_ms * 1000;
  while (s.hub.ConnectionCount() > 0 && core::SteadyNowUs() < deadline_us) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  if (s.hub.ConnectionCount() > 0) {
    spdlog::warn("station-server: {} connection(s) did not close in time; stopping anyway",
                 s.hub.ConnectionCount());
  }
  s.ioc.stop();
  for (auto& t : s.threads) t.join();
  s.threads.clear();
  s.workers.join();
  spdlog::info("station-server: stopped");
}

uint16_t StationServer::port() const { return impl_->listener ? impl_->listener->port() : 0; }

void StationServer::BroadcastEvent(std::string json_text) {
  impl_->hub.Broadcast(std::make_shared<const std::string>(std::move(json_text)), false);
}

core::Status StationServer::FeedFrame(const core::FrameMessage& frame) {
  auto index = impl_->registry.IndexOf(frame.camera);
  if (!index) return core::Fail("frame: unknown camera '" + frame.camera + "'");
  {
    std::lock_guard lock(impl_->feed_mutex);
    auto& fed = impl_->fed_cameras;
    if (std::find(fed.begin(), fed.end(), *index) == fed.end()) {
      fed.push_back(*index);
      impl_->pipeline.CameraConnected(*index);
    }
  }
  return net::IngestFrame(impl_->context, *index, frame, core::SteadyNowUs(),
                          /*wait_for_room=*/true);
}

void StationServer::EndFeed() {
  std::lock_guard lock(impl_->feed_mutex);
  for (size_t c : impl_->fed_cameras) impl_->pipeline.CameraLost(c);
  impl_->fed_cameras.clear();
  impl_->pipeline.Flush();
}

const CameraRegistry& StationServer::cameras() const { return impl_->registry; }
const Metrics& StationServer::metrics() const { return impl_->metrics; }
TrackingPipelineStats StationServer::tracking_stats() const { return impl_->pipeline.stats(); }

}  // namespace station::server
