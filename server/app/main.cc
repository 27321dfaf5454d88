// station-server: the tracking server of the training station (spec section 5).
#include <pthread.h>
#include <signal.h>
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <atomic>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <iostream>
#include <nlohmann/json.hpp>
#include <optional>
#include <thread>
#include <vector>

#include "core/io/file_io.h"
#include "ct/volume_io.h"
#include "server/app/agent_token.h"
#include "server/app/calibration_card.h"
#include "server/app/demo_data.h"
#include "server/registration/registration_routes.h"
#include "server/registration/registration_service.h"
#include "server/replay.h"
#include "server/sessions/sessions_module.h"
#include "server/sessions/user_command.h"
#include "server/station_server.h"
#include "server/views/ct_view_provider.h"

#ifndef STATION_SOURCE_DIR
#define STATION_SOURCE_DIR ""
#endif

namespace {

namespace fs = std::filesystem;

fs::path ExecutableDir() {
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  return ec ? fs::path() : exe.parent_path();
}

// A bundled file (e.g. "data/demo/tool.json" or "web"): beside an installed
// binary (../share/station/...), in the source tree of a build, or under
// the current folder. Empty when none exists.
fs::path FindBundled(const fs::path& relative) {
  const fs::path exe_dir = ExecutableDir();
  std::vector<fs::path> candidates;
  if (!exe_dir.empty()) {
    candidates.push_back(exe_dir / ".." / "share" / "station" / relative);
    candidates.push_back(exe_dir / ".." / ".." / ".." / relative);  // build/<preset>/bin
  }
  if (const char* src = std::getenv("STATION_SOURCE_DIR"); src && *src)
    candidates.push_back(fs::path(src) / relative);
  if (*STATION_SOURCE_DIR) candidates.push_back(fs::path(STATION_SOURCE_DIR) / relative);
  candidates.push_back(fs::current_path() / relative);
  for (const auto& c : candidates) {
    std::error_code ec;
    if (fs::exists(c, ec)) return fs::weakly_canonical(c, ec);
  }
  return {};
}

constexpr const char* kBundledCt = "data/ct/totalseg-example-ct/example_ct.nii.gz";

// What each session records of the calibration: the file's content, plus
// its card under "card" when there is one.
std::string SessionCalibrationJson(const station::core::Calibration& calibration,
                                   const nlohmann::json& card) {
  nlohmann::json out = nlohmann::json::parse(station::core::EncodeCalibration(calibration));
  if (!card.is_null()) out["card"] = card;
  return out.dump();
}

int Fail(const std::string& message) {
  std::cerr << "station-server: " << message << "\n";
  return 1;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "station-server: synchronises the cameras' marker centroids, triangulates and fits the "
      "tool, and serves live poses, REST and the web app on one port."};
  std::string calibration_path, tool_path, ct_path, registration_path, fiducials_path, targets_path,
      replay_path, bind = "127.0.0.1";
  std::string data_dir = "./station-data", agent_token_flag, web_dir, log_level = "info";
  int port = 8080, io_threads = 2;
  bool replay_fast = false, raw = false;
  double fps = 30.0;
  app.add_option("--calibration", calibration_path,
                 "calibration.json (default: the bundled demo rig)");
  app.add_option("--tool", tool_path, "tool.json (default: the thesis probe)");
  app.add_option("--ct", ct_path, "CT series folder or volume for the virtual fluoroscopy views");
  app.add_option("--registration", registration_path, "registration.json (CT from world)");
  app.add_option("--fiducials", fiducials_path,
                 "the CT's fiducial beads (frame.json format, CT patient mm) for the "
                 "registration wizard (default: fiducials.json beside the CT)");
  app.add_option("--targets", targets_path,
                 "the CT's anatomical targets ({\"targets\":[{\"name\",\"ct\":[x,y,z]}]}, CT "
                 "patient mm): each session reports the tip's closest approach (default: "
                 "targets.json beside the CT)");
  app.add_option("--port", port, "TCP port (0: any free port)")
      ->capture_default_str()
      ->check(CLI::Range(0, 65535));
  app.add_option("--bind", bind, "address to listen on")->capture_default_str();
  app.add_option("--data", data_dir, "folder for the database and state")->capture_default_str();
  app.add_option(
      "--agent-token", agent_token_flag,
      "token agents must present (default: env STATION_AGENT_TOKEN, else generated and kept "
      "in the data folder)");
  app.add_option("--replay", replay_path,
                 "feed a recording (*.jsonl of frame messages) through the pipeline");
  app.add_flag("--replay-fast", replay_fast,
               "replay as fast as possible instead of at the recorded pace");
  app.add_option("--web", web_dir, "folder of the web app (default: the bundled web/)");
  app.add_option("--fps", fps,
                 "nominal camera frame rate, for the synchronisation window until the "
                 "cameras' own rates are known")
      ->capture_default_str()
      ->check(CLI::Range(1.0, 1000.0));
  app.add_flag("--raw", raw, "no jitter filter: publish the unfiltered poses");
  app.add_option("--io-threads", io_threads, "I/O threads")
      ->capture_default_str()
      ->check(CLI::Range(1, 64));
  app.add_option("--log-level", log_level, "trace, debug, info, warn, error")
      ->capture_default_str();
  // `station-server user add NAME [--data DIR]`, password on stdin (spec section 5).
  std::string user_name;
  CLI::App* user = app.add_subcommand("user", "manage instructor accounts");
  user->require_subcommand(1);
  CLI::App* user_add = user->add_subcommand(
      "add", "create an instructor; the password is read from stdin (one line)");
  user_add->add_option("NAME", user_name, "instructor name")->required();
  user_add->add_option("--data", data_dir, "folder for the database and state")
      ->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  if (*user_add) {
    station::sessions::ScopedNoEcho no_echo;
    if (no_echo.active()) std::cerr << "password for " << user_name << ": " << std::flush;
    const int rc =
        station::sessions::RunUserAdd(user_name, data_dir, std::cin, std::cout, std::cerr);
    if (no_echo.active()) std::cerr << "\n";
    return rc;
  }

  spdlog::set_level(spdlog::level::from_str(log_level));
  if (replay_fast && replay_path.empty()) return Fail("--replay-fast needs --replay FILE");

  // Calibration and tool: files when given, the bundled demo otherwise.
  station::core::Calibration calibration;
  nlohmann::json calibration_card;  // null: none beside the calibration
  if (!calibration_path.empty()) {
    auto c = station::core::LoadCalibration(calibration_path);
    if (!c.ok()) return Fail(c.error().message);
    calibration = std::move(c).value();
    auto card = station::server::LoadCardBeside(calibration_path);
    if (!card.ok()) return Fail(card.error().message);
    calibration_card = std::move(card).value();
    if (!calibration_card.is_null()) {
      spdlog::info("calibration card: {} ({})",
                   station::server::CardPathFor(calibration_path).string(),
                   calibration_card.value("pass", false) ? "pass" : "FAIL: check the calibration");
    }
  } else if (fs::path demo = FindBundled("data/demo/calibration.json"); !demo.empty()) {
    auto c = station::core::LoadCalibration(demo);
    if (!c.ok()) return Fail(c.error().message);
    calibration = std::move(c).value();
    spdlog::info("calibration: bundled demo {}", demo.string());
  } else {
    auto c = station::core::ParseCalibration(station::server::DemoCalibrationJson(),
                                             "built-in demo calibration");
    if (!c.ok()) return Fail(c.error().message);
    calibration = std::move(c).value();
    spdlog::info("calibration: built-in demo rig (two cameras 'left', 'right')");
  }
  if (calibration.cameras.empty()) return Fail("the calibration has no cameras");
  station::core::ToolDefinition tool = station::core::ThesisProbe();
  if (!tool_path.empty()) {
    auto t = station::core::LoadTool(tool_path);
    if (!t.ok()) return Fail(t.error().message);
    tool = std::move(t).value();
  } else if (fs::path demo = FindBundled("data/demo/tool.json"); !demo.empty()) {
    auto t = station::core::LoadTool(demo);
    if (!t.ok()) return Fail(t.error().message);
    tool = std::move(t).value();
  }
  namespace reg = station::registration;
  reg::RegistrationState registration;  // in force; recorded with each session
  std::optional<station::core::RigidTransform> ct_from_world;
  if (!registration_path.empty()) {
    auto r = station::core::LoadRegistration(registration_path);
    if (!r.ok()) return Fail(r.error().message);
    spdlog::info("registration: {} (FRE {:.2f} mm)", registration_path, r->fre_mm);
    registration = {*r, reg::RegistrationSource::kFile};
    ct_from_world = r->ct_from_world;
  }
  const fs::path saved_registration = fs::path(data_dir) / "solved-registration.json";
  // The C-arm views: the given CT, else the bundled pelvis CT.
  std::shared_ptr<station::server::CtViewProvider> views;
  std::string ct_source_text;
  {
    fs::path ct_source = ct_path.empty() ? FindBundled(kBundledCt) : fs::path(ct_path);
    if (ct_source.empty()) {
      spdlog::warn("no CT given and the bundled CT ({}) is missing: no C-arm views", kBundledCt);
    } else {
      spdlog::info("CT: loading {}", ct_source.string());
      auto volume = station::ct::LoadVolume(ct_source);
      if (!volume.ok()) return Fail("--ct: " + volume.error().message);
      std::error_code ec;
      ct_source_text = fs::weakly_canonical(ct_source, ec).string();
      const Eigen::Vector3d iso = station::server::DefaultIsocentre(*volume);
      if (!ct_from_world) {
        auto saved = reg::LoadSolvedRegistration(saved_registration.string(), ct_source_text);
        if (!saved.ok()) return Fail(saved.error().message);
        if (*saved) {
          spdlog::info("registration: the last one solved for this CT, {} (FRE {:.2f} mm)",
                       saved_registration.string(), (*saved)->fre_mm);
          registration = {**saved, reg::RegistrationSource::kSolved};
          ct_from_world = (*saved)->ct_from_world;
        } else {
          ct_from_world = station::server::DefaultCtFromWorld(calibration, iso);
          registration.registration.ct_from_world = *ct_from_world;
          spdlog::info(
              "CT: no registration given; the workspace centre is placed on the isocentre");
        }
      }
      station::server::CtViewOptions view_options;
      view_options.isocentre_mm = iso;
      auto provider = station::server::CtViewProvider::Create(std::move(volume).value(),
                                                              *ct_from_world, view_options);
      if (!provider.ok()) return Fail(provider.error().message);
      views = std::move(provider).value();
    }
  }
  if (!fiducials_path.empty() && !views) return Fail("--fiducials needs a CT (--ct)");
  auto fiducials = reg::FindFiducials(fiducials_path, ct_path);
  if (!fiducials.ok()) return Fail("--fiducials: " + fiducials.error().message);
  if (!fiducials->source.empty()) {
    spdlog::info("registration: {} fiducials from {}", fiducials->fiducials.size(),
                 fiducials->source);
  } else if (views) {
    spdlog::info("registration: this CT has no fiducial list (--fiducials): no live registration");
  }
  if (!targets_path.empty() && !views) return Fail("--targets needs a CT (--ct)");
  auto targets = reg::FindTargets(targets_path, ct_path);
  if (!targets.ok()) return Fail("--targets: " + targets.error().message);
  if (!targets->source.empty()) {
    spdlog::info("sessions: {} CT targets from {}", targets->targets.size(), targets->source);
  }
  std::optional<std::vector<station::core::FrameMessage>> recording;
  if (!replay_path.empty()) {
    auto r = station::server::LoadRecording(replay_path);
    if (!r.ok()) return Fail(r.error().message);
    recording = std::move(r).value();
  }

  auto token = station::server::ResolveAgentToken(agent_token_flag,
                                                  std::getenv("STATION_AGENT_TOKEN"), data_dir);
  if (!token.ok()) return Fail(token.error().message);
  if (token->generated) {
    spdlog::info("agent token: generated and saved in {}", token->source);
  } else {
    spdlog::info("agent token: from {}", token->source);
  }

  station::server::StationServerOptions options;
  options.bind_address = bind;
  options.port = static_cast<uint16_t>(port);
  options.io_threads = io_threads;
  options.agent_token = token->token;
  options.web_root = web_dir.empty() ? FindBundled("web") : fs::path(web_dir);
  if (options.web_root.empty()) spdlog::warn("web app folder not found; only the API is served");
  options.tracking.sync.fps = fps;
  options.calibration_card = calibration_card;
  options.tracking.estimator.filter = !raw;
  if (auto status = options.Validate(); !status.ok()) return Fail(status.error().message);

  // Signals are taken by this thread only (sigwait), never by a worker.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGINT);
  sigaddset(&signals, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);

  // A solved registration moves the views, is kept for the next start, and
  // tells the browsers to reload the views' P.
  std::function<void(std::string)> broadcast;  // set before the server starts
  reg::RegistrationService registration_service(
      std::move(fiducials->fiducials), registration,
      [&views, &broadcast, saved_registration, ct_source_text](const reg::RegistrationState& s) {
        if (views) views->SetCtFromWorld(s.registration.ct_from_world);
        spdlog::info("registration: solved, FRE {:.2f} mm over {} fiducials", s.registration.fre_mm,
                     s.registration.points.size());
        if (auto st = reg::SaveSolvedRegistration(saved_registration.string(), s.registration,
                                                  ct_source_text);
            !st.ok()) {
          spdlog::error("registration: not saved: {}", st.error().message);
        }
        if (broadcast) {
          broadcast(station::core::Encode(station::core::RegistrationEventMessage{
              reg::RegistrationService::SourceName(s.source), s.registration.fre_mm}));
        }
      });

  // Sessions: each records the calibration and registration in force.
  auto sessions = station::sessions::SessionsModule::Open(
      data_dir, [calibration_json = SessionCalibrationJson(calibration, calibration_card),
                 &registration_service, ct_targets = targets->targets] {
        // The CT's targets in the world through the registration in force.
        const reg::RegistrationState state = registration_service.current();
        const station::core::RigidTransform world_from_ct =
            state.registration.ct_from_world.Inverse();
        std::vector<station::sessions::Target> world_targets;
        for (const auto& t : ct_targets) world_targets.push_back({t.name, world_from_ct * t.ct});
        return station::sessions::SessionSetup{calibration_json, reg::RegistrationJson(state),
                                               std::move(world_targets)};
      });
  if (!sessions.ok()) return Fail(sessions.error().message);

  station::server::StationServer server(std::move(calibration), std::move(tool), options);
  (*sessions)->Attach(server);
  reg::AddRegistrationRoutes(server.router(), (*sessions)->accounts(), registration_service);
  server.AddPoseObserver([&registration_service](const station::core::PoseMessage& pose) {
    registration_service.OnPose(pose, station::server::SteadyNowUs());
  });
  broadcast = [&server](std::string event) { server.BroadcastEvent(std::move(event)); };
  if (views) {
    server.SetViewProvider(views);
    views->StartPresetRendering();  // its own thread, off the I/O threads
  }
  if (auto status = server.Start(); !status.ok()) return Fail(status.error().message);

  std::atomic<bool> stop{false};
  std::thread replay_thread;
  if (recording) {
    replay_thread = std::thread([&] {
      spdlog::info("replay: {} frames from {}{}", recording->size(), replay_path,
                   replay_fast ? " (fast)" : "");
      const auto summary = station::server::Replay(*recording, server, replay_fast, stop);
      spdlog::info("replay: finished, {} frames fed, {} rejected", summary.frames,
                   summary.rejected);
    });
  }
  int signal_number = 0;
  sigwait(&signals, &signal_number);
  spdlog::info("received {}", signal_number == SIGINT ? "SIGINT" : "SIGTERM");
  stop = true;
  if (replay_thread.joinable()) replay_thread.join();
  (*sessions)->Detach();
  server.Stop();
  return 0;
}
