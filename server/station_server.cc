// The station server: wiring of listener, hub, pipeline, routes and timers,
// and graceful shutdown.
#include "server/station_server.h"

#include <spdlog/spdlog.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <boost/asio/executor_work_guard.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/thread_pool.hpp>
#include <chrono>
#include <mutex>
#include <set>
#include <string>
#include <string_view>
#include <thread>
#include <utility>
#include <vector>

#include "core/io/clock.h"
#include "core/io/tls_fingerprint.h"
#include "server/net/bounded_queue.h"
#include "server/net/http_session.h"
#include "server/net/hub.h"
#include "server/net/listener.h"
#include "server/net/request_checks.h"
#include "server/net/server_context.h"
#include "server/net/static_files.h"
#include "server/net/tls_context.h"
#include "server/net/url_signer.h"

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
using net::UrlSigner;
using tracking::FrameSet;
using tracking::TrackingPipeline;
using tracking::TrackingPipelineStats;

namespace asio = boost::asio;

namespace {

// A camera as the drift watch sees it (GET /api/cameras "drift", and the
// {"type":"drift"} live event; docs/interfaces.md).
nlohmann::json DriftJson(const tracking::CameraDrift& d) {
  return {{"live_rms_px", d.live_rms_px},
          {"threshold_px", d.threshold_px},
          {"calibration_rms_px", d.calibration_rms_px},
          {"samples", d.samples},
          {"drifting", d.drifting}};
}

// The names a Host header may carry (besides IP literals): localhost, this
// machine's host name as given and with ".local" (mDNS), and `extra`.
std::vector<std::string> AllowedHosts(const std::vector<std::string>& extra) {
  std::vector<std::string> names = {"localhost"};
  char host[256] = {};
  if (::gethostname(host, sizeof host - 1) == 0 && host[0] != '\0') {
    names.push_back(net::HostName(host));
    names.push_back(net::HostName(host) + ".local");
  }
  for (const auto& name : extra) names.push_back(net::HostName(name));
  return names;
}

}  // namespace

struct StationServer::Impl {
  Impl(core::Calibration calibration, core::ToolDefinition tool, StationServerOptions opts)
      : options(std::move(opts)),
        calibration_in_force(calibration),
        card_in_force(options.calibration_card),
        tools_in_force({tool}),
        registry(calibration.cameras),
        hub(CameraRegistry::kMaxCameras),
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
                       .ping_period_ms = options.ping_period_ms,
                       .read_timeout_ms = options.read_timeout_ms,
                       .write_timeout_ms = options.write_timeout_ms,
                       .failed_upgrade_delay_ms = options.failed_upgrade_delay_ms,
                       .allowed_hosts = AllowedHosts(options.allowed_hosts)};
    context.registry = &registry;
    context.pipeline = &pipeline;
    context.hub = &hub;
    context.agent_configs = &agent_configs;
    context.metrics = &metrics;
    context.router = &router;
    context.files = &files;
    context.run_blocking = [this](std::function<void()> task) {
      asio::post(workers, std::move(task));
    };
    context.cameras_message = [this] { return CamerasMessage(); };
    pipeline.SetDriftSink([this](const auto& state, const auto& changed) {
      for (size_t i : changed) OnDriftChanged(state[i]);
    });
    AddBuiltinRoutes();
  }

  // The periodic {"type":"cameras"} message, each camera with its drift
  // state (null until the watch has seen it), so a client that joins after
  // the {"type":"drift"} event still knows.
  std::string CamerasMessage() const {
    nlohmann::json message =
        nlohmann::json::parse(core::Encode(registry.Status(core::SteadyNowUs())));
    const auto drift = pipeline.drift();
    for (auto& camera : message["cameras"]) {
      const std::string name = camera.value("name", "");
      auto d =
          std::find_if(drift.begin(), drift.end(), [&](const auto& x) { return x.name == name; });
      camera["drift"] = d != drift.end() ? DriftJson(*d) : nlohmann::json(nullptr);
    }
    return message.dump();
  }

  // A camera started or stopped drifting: every live client hears it.
  void OnDriftChanged(const tracking::CameraDrift& d) {
    if (d.drifting) {
      spdlog::warn("tracking: camera '{}' drifts: live residual {:.1f} px over {:.1f} px", d.name,
                   d.live_rms_px, d.threshold_px);
    } else {
      spdlog::info("tracking: camera '{}' no longer drifts", d.name);
    }
    nlohmann::json event = DriftJson(d);
    event["type"] = "drift";
    event["camera"] = d.name;
    hub.Broadcast(std::make_shared<const std::string>(event.dump()), /*droppable=*/false);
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

  // Whether the request carries a valid instructor token.
  bool Instructor(const HttpRequest& r) const {
    if (!context.check_instructor_token) return false;
    const std::string token = net::PresentedToken(r);
    return !token.empty() && context.check_instructor_token(token);
  }

  // A camera's preview: images of the room, for instructors only (a token,
  // or the short-lived signed URL GET /api/cameras gave one, for <img>).
  HttpResponse PreviewResponse(const HttpRequest& r) {
    const std::string& name = r.params.at("name");
    const auto index = registry.IndexOf(name);
    if (!index) return ErrorResponse(core::NotFound("unknown camera '" + name + "'"));
    auto exp = r.query.find("exp"), sig = r.query.find("sig");
    const bool signed_ok =
        exp != r.query.end() && sig != r.query.end() &&
        signer.Verify(PreviewPath(name), exp->second, sig->second, core::SystemNowUs() / 1'000'000);
    if (!signed_ok && !Instructor(r)) {
      return ErrorResponse(core::Unauthenticated(
          "camera previews need an instructor token (or the signed preview_url of "
          "GET /api/cameras)"));
    }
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
  }

  static std::string PreviewPath(const std::string& camera) {
    return "/api/cameras/" + camera + "/preview.jpg";
  }

  // The preview's URL: signed for 5 minutes for an instructor (the
  // dashboard re-reads /api/cameras far more often), bare otherwise.
  std::string PreviewUrl(const std::string& camera, bool instructor) const {
    const std::string path = PreviewPath(camera);
    if (!instructor) return path;
    return path + "?" + signer.Sign(path, core::SystemNowUs() / 1'000'000 + 300);
  }

  nlohmann::json CamerasJson(bool instructor) const {
    const int64_t now_us = core::SteadyNowUs();
    const auto status = registry.Status(now_us);
    nlohmann::json out = nlohmann::json::array();
    const nlohmann::json card = calibration_card();
    const auto drift = pipeline.drift();
    for (size_t i = 0; i < status.cameras.size(); ++i) {
      const auto& s = status.cameras[i];
      const bool preview = registry.HasPreview(i, now_us);
      const auto calibrated = registry.Calibrated(i);
      const auto [width, height] = registry.ImageSize(i);
      // The `cameras` message's entry plus the calibration.
      nlohmann::json entry = core::CameraStatusToJson(s);
      entry["calibration_card"] = calibrated ? card : nlohmann::json(nullptr);
      entry["preview_url"] =
          preview ? nlohmann::json(PreviewUrl(s.name, instructor)) : nlohmann::json(nullptr);
      entry["width"] = width;
      entry["height"] = height;
      entry["model"] = !calibrated ? "none" : calibrated->has_model() ? "pinhole" : "dlt";
      entry["rms_px"] = calibrated ? nlohmann::json(calibrated->rms_px()) : nlohmann::json(nullptr);
      auto d =
          std::find_if(drift.begin(), drift.end(), [&](const auto& x) { return x.name == s.name; });
      entry["drift"] = d != drift.end() ? DriftJson(*d) : nlohmann::json(nullptr);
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
           {"poses_out", pipeline.stats().poses_out},
           // What agents pin (pi-agent --pin); null: plain HTTP (loopback).
           {"tls", tls_fingerprint.empty()
                       ? nlohmann::json(nullptr)
                       : nlohmann::json{{"fingerprint_sha256", tls_fingerprint}}}});
    });
    // Blocking: an instructor's token (for signed preview URLs) is checked
    // against the database.
    router.Add(
        "GET", "/api/cameras",
        [this](const HttpRequest& r) { return JsonResponse(CamerasJson(Instructor(r))); },
        net::RouteOptions{.blocking = true});
    router.Add(
        "GET", "/api/cameras/{name}/preview.jpg",
        [this](const HttpRequest& r) { return PreviewResponse(r); },
        net::RouteOptions{.blocking = true});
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

  // The TLS context and fingerprint of options.tls_cert/tls_key, if given.
  core::Status LoadTls() {
    if (options.tls_cert.empty()) return core::OkStatus();
    auto tls = net::MakeServerTlsContext(options.tls_cert, options.tls_key);
    if (!tls.ok()) return tls.error();
    auto fingerprint = core::CertificateFingerprintOfFile(options.tls_cert);
    if (!fingerprint.ok()) return fingerprint.error();
    context.tls = std::move(tls).value();
    tls_fingerprint = std::move(fingerprint).value();
    return core::OkStatus();
  }

  nlohmann::json calibration_card() const {
    std::lock_guard lock(in_force_mutex);
    return card_in_force;
  }

  StationServerOptions options;
  mutable std::mutex in_force_mutex;  // guards the three below
  core::Calibration calibration_in_force;
  nlohmann::json card_in_force;
  std::vector<core::ToolDefinition> tools_in_force;  // never empty
  CameraRegistry registry;
  Hub hub;
  net::AgentConfigs agent_configs{CameraRegistry::kMaxCameras};
  Metrics metrics;
  Router router;
  StaticFiles files;
  UrlSigner signer;  // preview URLs
  std::vector<PoseObserver> observers;
  ServerContext context;
  TrackingPipeline pipeline;
  asio::thread_pool workers;
  // Declared after everything the sessions reference, so it is destroyed
  // (with any session it still holds) before them.
  asio::io_context ioc;
  asio::executor_work_guard<asio::io_context::executor_type> work;
  asio::steady_timer cameras_timer;
  // render.jpg's own thread and queue (SetViewProvider): renders never hold
  // the worker pool that serves logins. After ioc: stopped before it goes.
  std::unique_ptr<net::BoundedQueue> render_queue;
  std::shared_ptr<Listener> listener;
  std::string tls_fingerprint;  // of the certificate in force; "" without TLS
  std::vector<std::thread> threads;
  std::atomic<bool> started{false};
  std::atomic<bool> stopping{false};
  int64_t started_us = core::SteadyNowUs();
  std::vector<size_t> fed_cameras;                           // cameras marked live by FeedFrame
  std::vector<std::pair<std::string, size_t>> large_bodies;  // AllowLargeBodies
  std::mutex feed_mutex;
};

StationServer::StationServer(core::Calibration calibration, core::ToolDefinition tool,
                             StationServerOptions options) {
  STATION_CHECK(calibration.cameras.size() <= CameraRegistry::kMaxCameras,
                "station server: the calibration has more cameras than the server takes");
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

void StationServer::AddFrameObserver(FrameObserver observer) {
  STATION_CHECK(!impl_->started.load(), "frame observers are added before Start()");
  impl_->context.frame_observers.push_back(std::move(observer));
}

namespace {

// Whether `path` matches a Router pattern: segment by segment, "{name}"
// matching any one non-empty segment.
bool MatchesPattern(std::string_view pattern, std::string_view path) {
  for (;;) {
    const size_t p = pattern.find('/'), q = path.find('/');
    const std::string_view a = pattern.substr(0, p), b = path.substr(0, q);
    const bool any = a.size() >= 2 && a.front() == '{' && a.back() == '}';
    if (any ? b.empty() : a != b) return false;
    if (p == std::string_view::npos || q == std::string_view::npos)
      return p == std::string_view::npos && q == std::string_view::npos;
    pattern.remove_prefix(p + 1);
    path.remove_prefix(q + 1);
  }
}

}  // namespace

void StationServer::AllowLargeBodies(std::string pattern, size_t bytes) {
  STATION_CHECK(!impl_->started.load(), "body limits are set before Start()");
  impl_->large_bodies.emplace_back(std::move(pattern), bytes);
  impl_->context.body_limit_for = [this](std::string_view target) {
    const std::string_view path = target.substr(0, target.find('?'));
    for (const auto& [allowed, limit] : impl_->large_bodies)
      if (MatchesPattern(allowed, path)) return limit;
    return impl_->options.max_request_body_bytes;
  };
}

void StationServer::SetLiveMessageHandler(LiveMessageHandler handler) {
  STATION_CHECK(!impl_->started.load(), "the live message handler is set before Start()");
  impl_->context.on_live_message = std::move(handler);
}

void StationServer::SetInstructorCheck(std::function<bool(const std::string& token)> check) {
  STATION_CHECK(!impl_->started.load(), "the instructor check is set before Start()");
  impl_->context.check_instructor_token = std::move(check);
}

void StationServer::SetViewProvider(std::shared_ptr<const ViewProvider> provider) {
  STATION_CHECK(!impl_->started.load(), "the view provider is set before Start()");
  STATION_CHECK(provider != nullptr, "view provider must not be null");
  // The preset ids are fixed (a registration moves their P, not their ids):
  // browsers' view/shot messages must name one of them, or "custom": the
  // C-arm moved off the presets, its angles in the message (issue 18).
  std::set<std::string> ids;
  for (const auto& view : provider->Views()) ids.insert(view.id);
  impl_->context.known_view = [ids = std::move(ids)](const std::string& id) {
    return ids.count(id) > 0 || id == "custom";
  };
  // One render at a time (each takes a core or more) and four waiting: a
  // burst of angle changes gets 429 rather than a growing backlog.
  impl_->render_queue = std::make_unique<net::BoundedQueue>(/*threads=*/1, /*capacity=*/4);
  RegisterViewRoutes(impl_->router, std::move(provider),
                     [queue = impl_->render_queue.get()](std::function<void(bool)> task) {
                       queue->Submit(std::move(task));
                     });
}

core::Status StationServer::Start() {
  STATION_CHECK(!impl_->started.load(), "station server started twice");
  STATION_RETURN_IF_ERROR(impl_->LoadTls());
  impl_->listener = std::make_shared<Listener>(
      impl_->ioc, impl_->context,
      net::ListenerOptions{
          .max_connections = impl_->options.max_connections,
          .max_connections_per_address = impl_->options.max_connections_per_address});
  STATION_RETURN_IF_ERROR(impl_->listener->Open(impl_->options.bind_address, impl_->options.port));
  impl_->started = true;
  impl_->started_us = core::SteadyNowUs();
  impl_->pipeline.Start();
  impl_->listener->Run();
  impl_->ScheduleCameras();
  impl_->StartIoThreads();
  const bool tls = impl_->context.tls != nullptr;
  spdlog::info("station-server listening on {}://{}:{}/", tls ? "https" : "http",
               impl_->options.bind_address, port());
  if (tls) spdlog::info("TLS certificate SHA-256 fingerprint: {}", impl_->tls_fingerprint);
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
  if (s.render_queue) s.render_queue->Stop();
  for (auto& t : s.threads) t.join();
  s.threads.clear();
  s.workers.join();
  spdlog::info("station-server: stopped");
}

uint16_t StationServer::port() const { return impl_->listener ? impl_->listener->port() : 0; }

void StationServer::BroadcastEvent(std::string json_text) {
  impl_->hub.Broadcast(std::make_shared<const std::string>(std::move(json_text)), false);
}

void StationServer::BroadcastEvent(std::string full, std::string redacted) {
  impl_->hub.BroadcastEvent(std::make_shared<const std::string>(std::move(full)),
                            std::make_shared<const std::string>(std::move(redacted)));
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

core::Status StationServer::SetCalibration(core::Calibration calibration, nlohmann::json card,
                                           tracking::PoseEstimatorOptions estimator) {
  Impl& s = *impl_;
  STATION_RETURN_IF_ERROR(estimator.Validate());
  std::set<std::string> names;
  for (const auto& c : calibration.cameras) {
    if (c.name().empty()) return core::Fail("calibration: a camera has no name");
    if (!names.insert(c.name()).second)
      return core::Fail("calibration: camera '" + c.name() + "' appears twice");
  }
  for (size_t i = 0; i < s.registry.size(); ++i) names.insert(s.registry.Name(i));
  if (names.size() > CameraRegistry::kMaxCameras) {
    return core::Fail("calibration: with it the server would know " + std::to_string(names.size()) +
                      " cameras; it takes at most " + std::to_string(CameraRegistry::kMaxCameras));
  }
  std::lock_guard lock(s.in_force_mutex);  // one change at a time, in order
  const std::vector<size_t> slots = s.registry.SetCalibration(calibration.cameras);
  s.pipeline.SetCalibration(calibration.cameras, slots, std::move(estimator));
  s.calibration_in_force = std::move(calibration);
  s.card_in_force = std::move(card);
  spdlog::info("station-server: calibration with {} camera(s) in force",
               s.calibration_in_force.cameras.size());
  if (s.started.load())
    s.hub.Broadcast(std::make_shared<const std::string>(s.context.cameras_message()), false);
  return core::OkStatus();
}

void StationServer::SetTool(core::ToolDefinition tool) {
  std::lock_guard lock(impl_->in_force_mutex);
  auto& tools = impl_->tools_in_force;
  auto same = std::find_if(tools.begin(), tools.end(),
                           [&](const core::ToolDefinition& t) { return t.name == tool.name; });
  // A tool of another name takes the first's place (the single-tool station).
  *(same != tools.end() ? same : tools.begin()) = std::move(tool);
  impl_->pipeline.SetTools(tools);
}

void StationServer::SetTools(std::vector<core::ToolDefinition> tools) {
  STATION_CHECK(!tools.empty(), "station server: at least one tool");
  std::lock_guard lock(impl_->in_force_mutex);
  impl_->pipeline.SetTools(tools);
  impl_->tools_in_force = std::move(tools);
}

core::Calibration StationServer::calibration() const {
  std::lock_guard lock(impl_->in_force_mutex);
  return impl_->calibration_in_force;
}

nlohmann::json StationServer::calibration_card() const { return impl_->calibration_card(); }

core::ToolDefinition StationServer::tool() const {
  std::lock_guard lock(impl_->in_force_mutex);
  return impl_->tools_in_force.front();
}

std::vector<core::ToolDefinition> StationServer::tools() const {
  std::lock_guard lock(impl_->in_force_mutex);
  return impl_->tools_in_force;
}

core::Status StationServer::SendToAgent(const std::string& camera, std::string json_text) {
  const auto index = impl_->registry.IndexOf(camera);
  auto agent = index ? impl_->hub.Agent(*index) : nullptr;
  if (!agent) return core::NotFound("no agent is connected for camera '" + camera + "'");
  agent->Send(std::move(json_text));
  return core::OkStatus();
}

core::Result<net::ReportedConfig> StationServer::PushConfig(const std::string& camera,
                                                            nlohmann::json body,
                                                            std::chrono::milliseconds timeout) {
  const auto index = impl_->registry.IndexOf(camera);
  if (!index) return core::NotFound("unknown camera '" + camera + "'");
  auto agent = impl_->hub.Agent(*index);
  if (!agent) return core::Unavailable("no agent is connected for camera '" + camera + "'");
  const std::string request = impl_->agent_configs.Begin(*index);
  body["request"] = request;
  agent->Send(core::Encode(core::ConfigMessage{std::move(body)}));
  return impl_->agent_configs.Wait(request, timeout);
}

core::Result<std::optional<net::ReportedConfig>> StationServer::ReportedConfig(
    const std::string& camera) const {
  const auto index = impl_->registry.IndexOf(camera);
  if (!index) return core::NotFound("unknown camera '" + camera + "'");
  return impl_->agent_configs.Reported(*index);
}

bool StationServer::AgentConnected(const std::string& camera) const {
  const auto index = impl_->registry.IndexOf(camera);
  return index && impl_->hub.Agent(*index) != nullptr;
}

const CameraRegistry& StationServer::cameras() const { return impl_->registry; }
const Metrics& StationServer::metrics() const { return impl_->metrics; }
TrackingPipelineStats StationServer::tracking_stats() const { return impl_->pipeline.stats(); }

std::vector<tracking::CameraDrift> StationServer::drift() const { return impl_->pipeline.drift(); }

void StationServer::AddFrameSetTap(std::shared_ptr<tracking::FrameSetTap> tap) {
  impl_->pipeline.AddTap(std::move(tap));
}

void StationServer::RemoveFrameSetTap(const tracking::FrameSetTap* tap) {
  impl_->pipeline.RemoveTap(tap);
}

}  // namespace station::server
