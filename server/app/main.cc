// station-server: the tracking server of the training station (spec section 5).
#include <pthread.h>
#include <signal.h>
#include <spdlog/spdlog.h>
#include <sys/stat.h>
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

#include "core/io/clock.h"
#include "core/io/data_folder.h"
#include "core/io/file_io.h"
#include "ct/volume_cache.h"
#include "ct/volume_io.h"
#include "server/app/agent_token.h"
#include "server/app/calibration_card.h"
#include "server/app/demo_data.h"
#include "server/app/self_signed_cert.h"
#include "server/igtl/igtl_server.h"
#include "server/igtl/station_link.h"
#include "server/registration/registration_routes.h"
#include "server/registration/registration_service.h"
#include "server/registration/slicer_routes.h"
#include "server/replay.h"
#include "server/sessions/sessions_module.h"
#include "server/sessions/user_command.h"
#include "server/setup/calibration_routes.h"
#include "server/setup/calibration_service.h"
#include "server/setup/camera_config_routes.h"
#include "server/setup/capture_routes.h"
#include "server/setup/capture_service.h"
#include "server/setup/tool_routes.h"
#include "server/station_server.h"
#include "server/tracking/pose_gates.h"
#include "server/views/ct_view_provider.h"
#include "server/views/shot_tools.h"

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

namespace core = station::core;
namespace reg = station::server::registration;
namespace server = station::server;
namespace sessions = station::server::sessions;
namespace setup = station::server::setup;

// The command line (spec section 5).
struct CommandLine {
  std::string calibration_path, tool_path, ct_path, registration_path, fiducials_path, targets_path,
      replay_path, bind = "127.0.0.1";
  std::string data_dir = "./station-data", agent_token_flag, web_dir, log_level = "info";
  int port = 8080, io_threads = 2;
  bool replay_fast = false, raw = false, setup = false;
  double fps = 30.0;
  bool user_add = false;    // `station-server user add NAME`
  bool user_admin = false;  // `user add --admin`
  std::string user_name;
  // OpenIGTLink (spec section 6): 0 turns it off. A busy default port is
  // logged and skipped; a busy port given on the command line is an error.
  int igtl_port = 18944;
  bool igtl_port_given = false;
  double igtl_max_hz = 60.0;
  // Transport (issue 15): --tls auto | --tls-cert/--tls-key, --allow-host.
  std::string tls, tls_cert, tls_key;
  std::vector<std::string> allow_hosts;
  // The session store (spec section 6): "" = SQLite in --data.
  std::string database_url, station_name;
  int retention_days = 0;
  // The decoded-CT cache in DATA/cache/ct (ct/volume_cache.h): 0 turns it off.
  int ct_cache_mib = 2048;
  std::string command;  // "user list", "user remove", "user passwd", "backup"
  std::string backup_file;
};

// Everything main() builds, stage by stage; members in the order they are
// made, so that they are destroyed in reverse (the server before what its
// routes and hooks reference).
struct ServerState {
  CommandLine cli;
  std::optional<core::DataFolderLock> data_lock;  // held while the server runs
  core::Calibration calibration;
  nlohmann::json calibration_card;  // null: none beside the calibration
  // The tools tracked (a --tool file may hold a set, spec section 6); never empty.
  std::vector<core::ToolDefinition> tools = {core::ThesisProbe()};
  reg::RegistrationState registration;  // in force; recorded with each session
  std::optional<core::RigidTransform> ct_from_world;
  fs::path saved_registration;
  std::shared_ptr<server::views::CtViewProvider> views;  // the C-arm views; null: none
  std::string ct_source_text;
  reg::FiducialList fiducials;
  reg::CtTargetList targets;
  std::optional<std::vector<core::FrameMessage>> recording;
  server::StationServerOptions options;
  server::tracking::PoseEstimatorOptions base_estimator;  // before the gates
  sigset_t signals;
  std::function<void(std::string)> broadcast;  // set before the server starts
  std::unique_ptr<reg::RegistrationService> registration_service;
  std::unique_ptr<sessions::SessionsModule> sessions_module;
  // Before the server: its pose observer feeds this until the server stops.
  std::unique_ptr<server::igtl::IgtlServer> igtl;
  std::optional<server::StationServer> station_server;
  // After the server: destroyed (stopping a recording, telling the browsers)
  // while the server still exists, after Shutdown stopped its threads.
  std::unique_ptr<setup::CaptureService> captures;
  std::unique_ptr<setup::CalibrationService> calibration_service;
  std::atomic<bool> stop{false};
  std::thread replay_thread;
};

void AddServerOptions(CLI::App& app, CommandLine& cli) {
  app.add_option("--calibration", cli.calibration_path,
                 "calibration.json (default: the bundled demo rig)");
  app.add_option("--tool", cli.tool_path, "tool.json (default: the thesis probe)");
  app.add_flag("--setup", cli.setup,
               "start without a calibration, for setting up a new station from the dashboard "
               "(Set-up): agents of any camera connect and captures record them; nothing is "
               "tracked until a calibration is accepted")
      ->excludes("--calibration");
  app.add_option("--ct", cli.ct_path,
                 "CT series folder or volume for the virtual fluoroscopy views");
  app.add_option("--ct-cache-mib", cli.ct_cache_mib,
                 "bound of the decoded-CT cache in DATA/cache/ct, MiB (0 = off)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  app.add_option("--registration", cli.registration_path, "registration.json (CT from world)");
  app.add_option("--fiducials", cli.fiducials_path,
                 "the CT's fiducial beads (frame.json format, CT patient mm, or Slicer "
                 ".mrk.json/.fcsv markups) for the registration wizard (default: "
                 "fiducials.json beside the CT)");
  app.add_option("--targets", cli.targets_path,
                 "the CT's anatomical targets ({\"targets\":[{\"name\",\"ct\":[x,y,z]}]}, CT "
                 "patient mm, or Slicer .mrk.json/.fcsv markups): each session reports the tip's "
                 "closest approach (default: "
                 "targets.json beside the CT)");
  app.add_option("--port", cli.port, "TCP port (0: any free port)")
      ->capture_default_str()
      ->check(CLI::Range(0, 65535));
  app.add_option("--bind", cli.bind, "address to listen on (other than loopback only with TLS)")
      ->capture_default_str();
  app.add_option("--tls", cli.tls,
                 "'auto': HTTPS/WSS with a self-signed certificate made on first start in the "
                 "data folder (its SHA-256 is printed: agents --pin it)");
  app.add_option("--tls-cert", cli.tls_cert, "HTTPS/WSS with this PEM certificate (chain)");
  app.add_option("--tls-key", cli.tls_key, "the PEM private key of --tls-cert");
  app.add_option("--allow-host", cli.allow_hosts,
                 "a DNS name browsers and agents use for this station, besides IP addresses, "
                 "localhost and the host name (repeatable; '*': any)");
  app.add_option("--data", cli.data_dir, "folder for the database and state")
      ->capture_default_str();
  app.add_option(
      "--agent-token", cli.agent_token_flag,
      "token agents must present (default: env STATION_AGENT_TOKEN, else generated and kept "
      "in the data folder)");
  app.add_option("--replay", cli.replay_path,
                 "feed a recording (*.jsonl of frame messages) through the pipeline");
  app.add_flag("--replay-fast", cli.replay_fast,
               "replay as fast as possible instead of at the recorded pace");
  app.add_option("--web", cli.web_dir, "folder of the web app (default: the bundled web/)");
  app.add_option("--fps", cli.fps,
                 "nominal camera frame rate, for the synchronisation window until the "
                 "cameras' own rates are known")
      ->capture_default_str()
      ->check(CLI::Range(1.0, 1000.0));
  app.add_flag("--raw", cli.raw, "no jitter filter: publish the unfiltered poses");
  app.add_option("--igtl-port", cli.igtl_port,
                 "OpenIGTLink port for 3D Slicer (docs/slicer.md), on the --bind address; 0: off")
      ->capture_default_str()
      ->check(CLI::Range(0, 65535))
      ->each([&cli](const std::string&) { cli.igtl_port_given = true; });
  app.add_option("--igtl-max-hz", cli.igtl_max_hz,
                 "most poses a second sent to each OpenIGTLink client (0: every pose)")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 1000.0));
  app.add_option("--io-threads", cli.io_threads, "I/O threads")
      ->capture_default_str()
      ->check(CLI::Range(1, 64));
  app.add_option("--log-level", cli.log_level, "trace, debug, info, warn, error")
      ->capture_default_str();
  app.add_option("--station-name", cli.station_name,
                 "this station's name, recorded with each session (default: the host name)");
  app.add_option("--retention-days", cli.retention_days,
                 "delete the samples of sessions stopped more than N days ago, keeping their "
                 "metrics (0: keep everything)")
      ->capture_default_str()
      ->check(CLI::Range(0, 36500));
}

// --database and --data, as the server and each store subcommand take them.
void AddStoreOptions(CLI::App& app, CommandLine& cli, bool with_data = true) {
  app.add_option("--database", cli.database_url,
                 "postgresql://user@host:port/db for a centre's shared database (default: env "
                 "STATION_DATABASE, else SQLite in --data)");
  if (with_data) {
    app.add_option("--data", cli.data_dir, "folder for the database and state")
        ->capture_default_str();
  }
}

// `user list|remove NAME|passwd NAME` and `backup FILE` (spec section 6).
void AddStoreCommands(CLI::App& app, CLI::App& user, CommandLine& cli) {
  CLI::App* list = user.add_subcommand("list", "list the instructors");
  CLI::App* remove = user.add_subcommand("remove", "remove an instructor (sessions are kept)");
  CLI::App* passwd =
      user.add_subcommand("passwd", "set an instructor's password, read from stdin (one line)");
  for (CLI::App* sub : {remove, passwd})
    sub->add_option("NAME", cli.user_name, "instructor name")->required();
  for (CLI::App* sub : {list, remove, passwd}) {
    AddStoreOptions(*sub, cli);
    sub->callback([&cli, sub] { cli.command = "user " + sub->get_name(); });
  }
  CLI::App* backup = app.add_subcommand(
      "backup", "copy the station's SQLite database to FILE while it runs (PostgreSQL: pg_dump)");
  backup->add_option("FILE", cli.backup_file, "the copy to write")->required();
  AddStoreOptions(*backup, cli);
  backup->callback([&cli] { cli.command = "backup"; });
}

// Parses the command line into `cli`; an exit status when main is done
// (help, a parse error).
std::optional<int> ParseCommandLine(int argc, char** argv, CommandLine& cli) {
  CLI::App app{
      "station-server: synchronises the cameras' marker centroids, triangulates and fits the "
      "tool, and serves live poses, REST and the web app on one port."};
  AddServerOptions(app, cli);
  AddStoreOptions(app, cli, /*with_data=*/false);
  // `station-server user add NAME [--data DIR]`, password on stdin (spec section 5).
  CLI::App* user = app.add_subcommand("user", "manage instructor accounts");
  user->require_subcommand(1);
  CLI::App* user_add = user->add_subcommand(
      "add", "create an instructor; the password is read from stdin (one line)");
  user_add->add_option("NAME", cli.user_name, "instructor name")->required();
  user_add->add_option("--data", cli.data_dir, "folder for the database and state")
      ->capture_default_str();
  user_add->add_flag("--admin", cli.user_admin,
                     "the account may manage accounts (the first account always does)");
  AddStoreOptions(*user_add, cli, /*with_data=*/false);
  AddStoreCommands(app, *user, cli);
  CLI11_PARSE(app, argc, argv);
  cli.user_add = static_cast<bool>(*user_add);
  return std::nullopt;
}

sessions::StoreLocation StoreOf(const CommandLine& cli) {
  return {sessions::ResolveDatabaseUrl(cli.database_url), cli.data_dir, cli.station_name};
}

int RunUserAddCommand(const CommandLine& cli) {
  sessions::ScopedNoEcho no_echo;
  if (no_echo.active()) std::cerr << "password for " << cli.user_name << ": " << std::flush;
  const int rc = sessions::RunUserAdd(cli.user_name, StoreOf(cli), std::cin, std::cout, std::cerr,
                                      {}, cli.user_admin);
  if (no_echo.active()) std::cerr << "\n";
  return rc;
}

// The other store subcommands; nullopt when none was given.
std::optional<int> RunStoreCommand(const CommandLine& cli) {
  const sessions::StoreLocation where = StoreOf(cli);
  if (cli.command == "user list") return sessions::RunUserList(where, std::cout, std::cerr);
  if (cli.command == "user remove") {
    return sessions::RunUserRemove(cli.user_name, where, std::cout, std::cerr);
  }
  if (cli.command == "user passwd") {
    sessions::ScopedNoEcho no_echo;
    if (no_echo.active()) std::cerr << "new password for " << cli.user_name << ": " << std::flush;
    const int rc = sessions::RunUserPasswd(cli.user_name, where, std::cin, std::cout, std::cerr);
    if (no_echo.active()) std::cerr << "\n";
    return rc;
  }
  if (cli.command == "backup") {
    return sessions::RunBackup(cli.backup_file, where, std::cout, std::cerr);
  }
  return std::nullopt;
}

// Calibration and tool: files when given, the bundled demo otherwise.
core::Status LoadCalibrationAndTool(ServerState& s) {
  const CommandLine& cli = s.cli;
  const auto accepted = s.calibration_service->store().CurrentFile(setup::Slot::kCalibration);
  if (cli.setup) {
    spdlog::info("calibration: none (--setup): set up the station from the dashboard");
  } else if (cli.calibration_path.empty() && accepted) {
    // The calibration last accepted in the dashboard's set-up, with its card.
    auto c = core::LoadCalibration(*accepted);
    if (!c.ok()) return c.error();
    s.calibration = std::move(c).value();
    auto card = server::app::LoadCardBeside(accepted->string());
    if (!card.ok()) return card.error();
    s.calibration_card = std::move(card).value();
    spdlog::info("calibration: the one accepted in set-up, {}", accepted->string());
  } else if (!cli.calibration_path.empty()) {
    auto c = core::LoadCalibration(cli.calibration_path);
    if (!c.ok()) return c.error();
    s.calibration = std::move(c).value();
    auto card = server::app::LoadCardBeside(cli.calibration_path);
    if (!card.ok()) return card.error();
    s.calibration_card = std::move(card).value();
    if (!s.calibration_card.is_null()) {
      spdlog::info(
          "calibration card: {} ({})", server::app::CardPathFor(cli.calibration_path).string(),
          s.calibration_card.value("pass", false) ? "pass" : "FAIL: check the calibration");
    }
  } else if (fs::path demo = FindBundled("data/demo/calibration.json"); !demo.empty()) {
    auto c = core::LoadCalibration(demo);
    if (!c.ok()) return c.error();
    s.calibration = std::move(c).value();
    spdlog::info("calibration: bundled demo {}", demo.string());
  } else {
    auto c =
        core::ParseCalibration(server::app::DemoCalibrationJson(), "built-in demo calibration");
    if (!c.ok()) return c.error();
    s.calibration = std::move(c).value();
    spdlog::info("calibration: built-in demo rig (two cameras 'left', 'right')");
  }
  if (s.calibration.cameras.empty() && !cli.setup) {
    return core::Fail("the calibration has no cameras (start with --setup to set up a station)");
  }
  const auto accepted_tool = s.calibration_service->store().CurrentFile(setup::Slot::kTool);
  if (!cli.tool_path.empty()) {
    auto t = core::LoadToolSet(cli.tool_path);
    if (!t.ok()) return t.error();
    s.tools = std::move(t).value();
    if (s.tools.size() > 1) spdlog::info("tools: {} from {}", s.tools.size(), cli.tool_path);
    // The first tool is the pointer (fiducials, pivot, verification).
    if (s.tools.front().is_reference()) {
      return core::Fail(cli.tool_path +
                        ": the first tool is the pointer; list the reference tool '" +
                        s.tools.front().name + "' after it");
    }
  } else if (accepted_tool) {
    auto t = core::LoadTool(*accepted_tool);
    if (!t.ok()) return t.error();
    s.tools = {std::move(t).value()};
    spdlog::info("tool: the one accepted in set-up, {}", accepted_tool->string());
  } else if (fs::path demo = FindBundled("data/demo/tool.json"); !demo.empty()) {
    auto t = core::LoadTool(demo);
    if (!t.ok()) return t.error();
    s.tools = {std::move(t).value()};
  }
  return core::OkStatus();
}

core::Status LoadGivenRegistration(ServerState& s) {
  if (!s.cli.registration_path.empty()) {
    auto r = core::LoadRegistration(s.cli.registration_path);
    if (!r.ok()) return r.error();
    spdlog::info("registration: {} (FRE {:.2f} mm)", s.cli.registration_path, r->fre_mm);
    s.registration = {*r, reg::RegistrationSource::kFile};
    s.ct_from_world = r->ct_from_world;
  }
  s.saved_registration = fs::path(s.cli.data_dir) / "solved-registration.json";
  return core::OkStatus();
}

// Without a registration file: the last one solved for this CT, else the
// workspace centre on the isocentre.
core::Status ChooseCtRegistration(ServerState& s, const Eigen::Vector3d& iso) {
  if (s.ct_from_world) return core::OkStatus();
  auto saved = reg::LoadSolvedRegistration(s.saved_registration.string(), s.ct_source_text);
  if (!saved.ok()) return saved.error();
  if (*saved) {
    spdlog::info("registration: the last one solved for this CT, {} (FRE {:.2f} mm)",
                 s.saved_registration.string(), (*saved)->fre_mm);
    s.registration = {**saved, reg::RegistrationSource::kSolved};
    s.ct_from_world = (*saved)->ct_from_world;
  } else {
    s.ct_from_world = server::views::DefaultCtFromWorld(s.calibration, iso);
    s.registration.registration.ct_from_world = *s.ct_from_world;
    spdlog::info("CT: no registration given; the workspace centre is placed on the isocentre");
  }
  return core::OkStatus();
}

// The CT, through the decoded-volume cache in DATA/cache/ct unless it is off:
// a compressed CT is decoded once, then read at disk speed.
core::Result<station::ct::Volume> LoadCt(const fs::path& source, const CommandLine& cli) {
  if (cli.ct_cache_mib == 0) return station::ct::LoadVolume(source);
  station::ct::VolumeCacheOptions cache;
  cache.folder = fs::path(cli.data_dir) / "cache" / "ct";
  cache.max_bytes = std::uint64_t(cli.ct_cache_mib) << 20;
  const auto start = std::chrono::steady_clock::now();
  auto loaded = station::ct::LoadVolumeCached(source, cache);
  if (!loaded.ok()) return loaded.error();
  spdlog::info("CT: loaded in {:.0f} ms (cache: {})", core::MsSince(start),
               station::ct::CacheOutcomeName(loaded->outcome));
  return std::move(loaded->volume);
}

// The C-arm views: the given CT, else the bundled pelvis CT.
core::Status LoadCtViews(ServerState& s) {
  fs::path ct_source = s.cli.ct_path.empty() ? FindBundled(kBundledCt) : fs::path(s.cli.ct_path);
  if (ct_source.empty()) {
    spdlog::warn("no CT given and the bundled CT ({}) is missing: no C-arm views", kBundledCt);
    return core::OkStatus();
  }
  spdlog::info("CT: loading {}", ct_source.string());
  auto volume = LoadCt(ct_source, s.cli);
  if (!volume.ok()) return core::Fail("--ct: " + volume.error().message);
  std::error_code ec;
  s.ct_source_text = fs::weakly_canonical(ct_source, ec).string();
  const Eigen::Vector3d iso = server::views::DefaultIsocentre(*volume);
  STATION_RETURN_IF_ERROR(ChooseCtRegistration(s, iso));
  server::views::CtViewOptions view_options;
  view_options.isocentre_mm = iso;
  auto provider = server::views::CtViewProvider::Create(std::move(volume).value(), *s.ct_from_world,
                                                        view_options);
  if (!provider.ok()) return provider.error();
  s.views = std::move(provider).value();
  return core::OkStatus();
}

// The CT's fiducials and targets, and the recording to replay.
core::Status LoadCtListsAndRecording(ServerState& s) {
  const CommandLine& cli = s.cli;
  if (!cli.fiducials_path.empty() && !s.views) return core::Fail("--fiducials needs a CT (--ct)");
  auto fiducials = reg::FindFiducials(cli.fiducials_path, cli.ct_path);
  if (!fiducials.ok()) return core::Fail("--fiducials: " + fiducials.error().message);
  s.fiducials = std::move(fiducials).value();
  if (!s.fiducials.source.empty()) {
    spdlog::info("registration: {} fiducials from {}", s.fiducials.fiducials.size(),
                 s.fiducials.source);
  } else if (s.views) {
    spdlog::info("registration: this CT has no fiducial list (--fiducials): no live registration");
  }
  if (!cli.targets_path.empty() && !s.views) return core::Fail("--targets needs a CT (--ct)");
  auto targets = reg::FindTargets(cli.targets_path, cli.ct_path);
  if (!targets.ok()) return core::Fail("--targets: " + targets.error().message);
  s.targets = std::move(targets).value();
  if (!s.targets.source.empty()) {
    spdlog::info("sessions: {} CT targets from {}", s.targets.targets.size(), s.targets.source);
  }
  if (!cli.replay_path.empty()) {
    // Read and validated whole before start: a bad file is refused (its
    // errors name the line) before anything runs.
    auto r = core::LoadFrameRecording(cli.replay_path);
    if (!r.ok()) return r.error();
    s.recording = std::move(r).value();
  }
  return core::OkStatus();
}

// The agent token (flag, environment, or the data folder) and the server's
// options, validated here, where they enter (the StationServer constructor
// only asserts what this checked).
core::Status ResolveServerOptions(ServerState& s) {
  const CommandLine& cli = s.cli;
  auto token = server::app::ResolveAgentToken(cli.agent_token_flag,
                                              std::getenv("STATION_AGENT_TOKEN"), cli.data_dir);
  if (!token.ok()) return token.error();
  if (token->generated) {
    spdlog::info("agent token: generated and saved in {}", token->source);
  } else {
    spdlog::info("agent token: from {}", token->source);
  }
  server::StationServerOptions& options = s.options;
  options.bind_address = cli.bind;
  options.port = static_cast<uint16_t>(cli.port);
  auto tls = server::app::ResolveTls(cli.tls, cli.tls_cert, cli.tls_key, cli.data_dir);
  if (!tls.ok()) return tls.error();
  if (tls->generated) spdlog::info("TLS: self-signed certificate made in {}", tls->cert.string());
  options.tls_cert = tls->cert;
  options.tls_key = tls->key;
  options.allowed_hosts = cli.allow_hosts;
  options.io_threads = cli.io_threads;
  options.agent_token = token->token;
  options.web_root = cli.web_dir.empty() ? FindBundled("web") : fs::path(cli.web_dir);
  if (options.web_root.empty()) spdlog::warn("web app folder not found; only the API is served");
  options.tracking.sync.fps = cli.fps;
  options.calibration_card = s.calibration_card;
  options.tracking.estimator.filter = !cli.raw;
  // The pose gates follow the calibration's residuals (docs/server.md); the
  // defaults are their floors for every calibration put in force later.
  s.base_estimator = options.tracking.estimator;
  options.tracking.estimator =
      server::tracking::GatesForCalibration(s.calibration.cameras, s.base_estimator);
  return options.Validate();
}

// Signals are taken by the main thread only (sigwait), never by a worker.
void BlockSignals(ServerState& s) {
  sigemptyset(&s.signals);
  sigaddset(&s.signals, SIGINT);
  sigaddset(&s.signals, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &s.signals, nullptr);
}

// A solved registration moves the views, is kept for the next start, and
// tells the browsers to reload the views' P.
void MakeRegistrationService(ServerState& state) {
  state.registration_service = std::make_unique<reg::RegistrationService>(
      std::move(state.fiducials.fiducials), state.registration,
      [&views = state.views, &broadcast = state.broadcast,
       saved_registration = state.saved_registration, ct_source_text = state.ct_source_text,
       &igtl = state.igtl](const reg::RegistrationState& s) {
        if (views) views->SetCtFromWorld(s.registration.ct_from_world);
        if (igtl) igtl->SetRegistration(s.registration.ct_from_world);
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
  // A reference tool on the phantom: the registration is kept relative to it.
  for (const auto& tool : state.tools) {
    if (!tool.is_reference()) continue;
    state.registration_service->SetReferenceTool(tool.name, tool.tip_in_tool);
    spdlog::info("registration: kept relative to the reference tool '{}'", tool.name);
  }
}

sessions::SessionsModuleOptions SessionsOptions(const CommandLine& cli) {
  sessions::SessionsModuleOptions options;
  options.database_url = sessions::ResolveDatabaseUrl(cli.database_url);
  options.station_name = cli.station_name;
  options.retention.retention_days = cli.retention_days;
  return options;
}

// Sessions: each records the calibration and registration in force.
core::Status OpenSessions(ServerState& s) {
  auto opened = sessions::SessionsModule::Open(
      s.cli.data_dir,
      [&server = s.station_server, &registration_service = *s.registration_service,
       ct_targets = s.targets.targets] {
        // Read when a session starts: the calibration may have changed since.
        const std::string calibration_json =
            server ? SessionCalibrationJson(server->calibration(), server->calibration_card())
                   : std::string();
        // The CT's targets in the world through the registration in force
        // (with a reference tool: where the phantom is now).
        const reg::RegistrationState state = registration_service.current();
        const core::RigidTransform world_from_ct = registration_service.LiveCtFromWorld().Inverse();
        std::vector<sessions::Target> world_targets;
        for (const auto& t : ct_targets) world_targets.push_back({t.name, world_from_ct * t.ct});
        return sessions::SessionSetup{calibration_json, reg::RegistrationJson(state),
                                      std::move(world_targets)};
      },
      SessionsOptions(s.cli));
  if (!opened.ok()) return opened.error();
  s.sessions_module = std::move(opened).value();
  return core::OkStatus();
}

// A camera's pose re-solved from live sightings (drift watch): a tap on the
// pipeline's frame sets, read on the calibration job's thread.
setup::LiveTracking LiveTrackingOf(ServerState& s) {
  auto& srv = s.station_server;  // made later; the hooks run once it serves
  return setup::LiveTracking{
      .open_tap =
          [&srv] {
            auto tap = std::make_shared<server::tracking::FrameSetTap>();
            srv->AddFrameSetTap(tap);
            return tap;
          },
      .close_tap =
          [&srv](const server::tracking::FrameSetTap* tap) { srv->RemoveFrameSetTap(tap); },
      .gates =
          [&base = s.base_estimator](const core::Calibration& c) {
            return server::tracking::GatesForCalibration(c.cameras, base);
          },
      .calibration_in_force = [&srv] { return srv->calibration(); }};
}

// The set-up's calibration jobs and their history (DATA/calibration):
// accepted results go in force through the server without a restart.
core::Status OpenCalibrationService(ServerState& s) {
  setup::CalibrationServiceOptions options;
  options.data_dir = s.cli.data_dir;
  auto& srv = s.station_server;  // made later; the hooks run once it serves
  options.calibration_in_force = [&srv] { return srv->calibration(); };
  options.tool_in_force = [&srv] { return srv->tool(); };
  options.apply_calibration = [&srv, &base = s.base_estimator](const core::Calibration& c,
                                                               const nlohmann::json& card) {
    return srv->SetCalibration(c, card, server::tracking::GatesForCalibration(c.cameras, base));
  };
  options.apply_tool = [&srv](const core::ToolDefinition& tool) {
    srv->SetTool(tool);
    return core::OkStatus();
  };
  options.broadcast = [&srv](std::string text) { srv->BroadcastEvent(std::move(text)); };
  options.capture_recording = [&captures = s.captures](const std::string& id) {
    auto info =
        captures ? captures->Find(id) : core::Result<setup::CaptureInfo>(core::NotFound(id));
    return info.ok() && info->recording;
  };
  options.live = LiveTrackingOf(s);
  if (fs::path frame = FindBundled("data/demo/frame.json"); !frame.empty()) {
    auto points = core::LoadPointSet(frame);
    if (points.ok()) options.default_frame = std::move(points).value();
  }
  auto service = setup::CalibrationService::Create(std::move(options));
  if (!service.ok()) return service.error();
  s.calibration_service = std::move(service).value();
  return core::OkStatus();
}

// Set-up captures: every live agent's frames recorded on request, still
// uploads, progress to the browsers (docs/setup.md).
core::Status OpenCaptures(ServerState& s) {
  server::StationServer& srv = *s.station_server;
  setup::CaptureServiceOptions options;
  options.data_dir = s.cli.data_dir;
  options.agent_token = s.options.agent_token;
  setup::CaptureHooks hooks;
  hooks.calibration = [&srv]() -> std::optional<core::Calibration> {
    core::Calibration c = srv.calibration();
    if (c.cameras.empty()) return std::nullopt;
    return c;
  };
  hooks.image_size = [&srv](const std::string& camera) -> std::optional<std::pair<int, int>> {
    const auto index = srv.cameras().IndexOf(camera);
    if (!index) return std::nullopt;
    return srv.cameras().ImageSize(*index);
  };
  hooks.send_to_agent = [&srv](const std::string& camera, std::string text) {
    return srv.SendToAgent(camera, std::move(text));
  };
  hooks.broadcast = [&srv](std::string text) { srv.BroadcastEvent(std::move(text)); };
  hooks.steady_now_us = [] { return core::SteadyNowUs(); };
  hooks.system_now_us = [] { return core::SystemNowUs(); };
  s.captures = std::make_unique<setup::CaptureService>(options, std::move(hooks));
  STATION_RETURN_IF_ERROR(s.captures->Open());
  srv.AddFrameObserver([&captures = *s.captures](
                           const std::string& camera, const core::FrameMessage& frame,
                           int64_t receipt_us) { captures.OnFrame(camera, frame, receipt_us); });
  srv.AddPoseObserver([&captures = *s.captures, &srv](const core::PoseMessage& pose) {
    // Verification checks the tool the pivot step calibrated: the first one.
    if (pose.tool == srv.tool().name) captures.OnPose(pose, core::SystemNowUs());
  });
  setup::AddCaptureRoutes(srv.router(), s.sessions_module->accounts(), *s.captures);
  // A still is one full-resolution PNG: larger than any other request.
  srv.AllowLargeBodies("/api/captures/{id}/stills/{camera}", options.max_still_bytes + 4096);
  return core::OkStatus();
}

// Colour tuning: the agents' marker configs through the server (issue 14).
void AddCameraConfig(server::StationServer& srv, sessions::Accounts& accounts) {
  setup::CameraConfigHooks hooks;
  hooks.reported = [&srv](const std::string& camera) { return srv.ReportedConfig(camera); };
  hooks.connected = [&srv](const std::string& camera) { return srv.AgentConnected(camera); };
  hooks.push = [&srv](const std::string& camera, nlohmann::json body) {
    return srv.PushConfig(camera, std::move(body), std::chrono::milliseconds(5000));
  };
  hooks.steady_now_us = [] { return core::SteadyNowUs(); };
  setup::AddCameraConfigRoutes(srv.router(), accounts, std::move(hooks));
}

// The OpenIGTLink server (docs/slicer.md), fed by the station's poses.
core::Status StartIgtl(ServerState& s, server::StationServer& srv) {
  if (s.cli.igtl_port == 0) {
    spdlog::info("igtl: OpenIGTLink off (--igtl-port 0)");
    return core::OkStatus();
  }
  server::igtl::IgtlServerOptions options;
  options.bind_address = s.cli.bind;
  options.port = static_cast<uint16_t>(s.cli.igtl_port);
  options.max_hz = s.cli.igtl_max_hz;
  STATION_RETURN_IF_ERROR(options.Validate());
  auto started = server::igtl::IgtlServer::Start(options);
  if (!started.ok()) {
    if (s.cli.igtl_port_given) return started.error();
    spdlog::error("{}: OpenIGTLink off (--igtl-port N picks another port)",
                  started.error().message);
    return core::OkStatus();
  }
  s.igtl = std::move(started).value();
  server::igtl::StreamPoses(srv, *s.igtl);
  if (s.ct_from_world) {
    s.igtl->SetRegistration(s.registration_service->current().registration.ct_from_world);
  }
  spdlog::info("igtl: OpenIGTLink on {}:{} (at most {} poses/s per client)", s.cli.bind,
               s.igtl->port(), s.cli.igtl_max_hz);
  return core::OkStatus();
}

// The server with the sessions, registration and views hooked up, started.
core::Status StartServer(ServerState& s) {
  server::StationServer& srv =
      s.station_server.emplace(std::move(s.calibration), s.tools.front(), s.options);
  if (s.tools.size() > 1) srv.SetTools(s.tools);
  s.sessions_module->Attach(srv);
  reg::AddRegistrationRoutes(srv.router(), s.sessions_module->accounts(), *s.registration_service);
  reg::AddSlicerRoutes(srv.router(), s.sessions_module->accounts(), *s.registration_service,
                       s.targets.targets);
  srv.AddPoseObserver([&registration_service = *s.registration_service, &srv,
                       &igtl = s.igtl](const core::PoseMessage& pose) {
    // Fiducials are digitised with the first tool (the pointer) only.
    if (pose.tool == srv.tool().name) registration_service.OnPose(pose, core::SteadyNowUs());
    // The reference tool: browsers and Slicer follow the phantom.
    if (auto status = registration_service.OnReferencePose(pose, core::SteadyNowUs())) {
      srv.BroadcastEvent(std::move(*status));
      if (igtl) igtl->SetRegistration(registration_service.LiveCtFromWorld());
    }
  });
  s.broadcast = [&srv](std::string event) { srv.BroadcastEvent(std::move(event)); };
  STATION_RETURN_IF_ERROR(OpenCaptures(s));
  setup::AddCalibrationRoutes(srv.router(), s.sessions_module->accounts(), *s.calibration_service);
  setup::AddToolRoutes(srv.router(), [&srv] { return srv.tools(); });
  AddCameraConfig(srv, s.sessions_module->accounts());
  STATION_RETURN_IF_ERROR(StartIgtl(s, srv));
  if (s.views) {
    srv.SetViewProvider(s.views);
    // Realistic-mode shots show the tools where they were last seen.
    auto seen = std::make_shared<server::views::LatestToolPoses>();
    srv.AddPoseObserver(
        [seen](const core::PoseMessage& pose) { seen->Observe(pose, core::SteadyNowUs()); });
    server::RegisterShotRoute(
        srv.router(), s.views, [seen, &srv, &registration_service = *s.registration_service] {
          // Each tool as GET /api/tools gives it (default shaft and material).
          std::vector<core::ToolDefinition> tools = srv.tools();
          // The reference plate sits on the phantom, outside the C-arm's field.
          std::erase_if(tools, [](const core::ToolDefinition& t) { return t.is_reference(); });
          for (auto& tool : tools) {
            tool.shaft = setup::ShaftOf(tool);
            if (tool.material.empty()) tool.material = setup::kDefaultToolMaterial;
          }
          // The views are in the world of the solve: tools follow the reference.
          auto shot_tools = seen->ShotTools(tools, core::SteadyNowUs());
          const core::RigidTransform views_from_world = registration_service.ViewsFromWorld();
          for (auto& t : shot_tools) {
            t.tip = views_from_world * t.tip;
            t.axis = views_from_world.rotation * t.axis;
          }
          return shot_tools;
        });
    s.views->StartPresetRendering();  // its own thread, off the I/O threads
  }
  return srv.Start();
}

void StartReplay(ServerState& s) {
  if (!s.recording) return;
  s.replay_thread = std::thread([&s] {
    spdlog::info("replay: {} frames from {}{}", s.recording->size(), s.cli.replay_path,
                 s.cli.replay_fast ? " (fast)" : "");
    const auto summary = server::Replay(*s.recording, *s.station_server, s.cli.replay_fast, s.stop);
    spdlog::info("replay: finished, {} frames fed, {} rejected", summary.frames, summary.rejected);
  });
}

void WaitForSignal(ServerState& s) {
  int signal_number = 0;
  sigwait(&s.signals, &signal_number);
  spdlog::info("received {}", signal_number == SIGINT ? "SIGINT" : "SIGTERM");
}

void Shutdown(ServerState& s) {
  s.stop = true;
  if (s.replay_thread.joinable()) s.replay_thread.join();
  s.sessions_module->Detach();
  s.station_server->Stop();
}

// One server per data folder, taken before anything in it is read or
// written (crash recovery would close the other server's running session).
// What the server writes there is private (password hashes, trainee names).
core::Status LockDataFolder(ServerState& s) {
  ::umask(0077);
  auto lock = core::DataFolderLock::Acquire(s.cli.data_dir);
  if (!lock.ok()) return lock.error();
  s.data_lock.emplace(std::move(lock).value());
  return core::MakeFilesPrivate(s.cli.data_dir,
                                {"station.db", "station.db-wal", "station.db-shm", "agent-token"});
}

// The stages after the command line; an error ends the start-up.
core::Status Serve(ServerState& s) {
  spdlog::set_level(spdlog::level::from_str(s.cli.log_level));
  if (s.cli.replay_fast && s.cli.replay_path.empty()) {
    return core::Fail("--replay-fast needs --replay FILE");
  }
  STATION_RETURN_IF_ERROR(LockDataFolder(s));
  STATION_RETURN_IF_ERROR(OpenCalibrationService(s));
  STATION_RETURN_IF_ERROR(LoadCalibrationAndTool(s));
  STATION_RETURN_IF_ERROR(LoadGivenRegistration(s));
  STATION_RETURN_IF_ERROR(LoadCtViews(s));
  STATION_RETURN_IF_ERROR(LoadCtListsAndRecording(s));
  STATION_RETURN_IF_ERROR(ResolveServerOptions(s));
  BlockSignals(s);
  MakeRegistrationService(s);
  STATION_RETURN_IF_ERROR(OpenSessions(s));
  STATION_RETURN_IF_ERROR(StartServer(s));
  StartReplay(s);
  WaitForSignal(s);
  Shutdown(s);
  return core::OkStatus();
}

}  // namespace

int main(int argc, char** argv) {
  ServerState state;
  if (auto rc = ParseCommandLine(argc, argv, state.cli)) return *rc;
  if (state.cli.user_add) return RunUserAddCommand(state.cli);
  if (auto rc = RunStoreCommand(state.cli)) return *rc;
  if (auto status = Serve(state); !status.ok()) return Fail(status.error().message);
  return 0;
}
