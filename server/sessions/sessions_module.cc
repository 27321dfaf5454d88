// Wiring of the sessions module into the station server.
#include "server/sessions/sessions_module.h"

#include <spdlog/spdlog.h>

#include "core/io/clock.h"
#include "server/sessions/session_routes.h"

namespace station::server::sessions {

core::Result<std::unique_ptr<SessionsModule>> SessionsModule::Open(
    const std::filesystem::path& data_dir, SetupProvider setup, SessionsModuleOptions options) {
  STATION_RETURN_IF_ERROR(options.accounts.Validate());
  STATION_RETURN_IF_ERROR(options.service.Validate());
  STATION_RETURN_IF_ERROR(options.retention.Validate());
  std::unique_ptr<SessionsModule> module(new SessionsModule());
  if (options.database_url.empty()) {
    options.store.station_name =
        options.station_name.empty() ? DefaultStationName() : options.station_name;
    auto store = SqliteSessionStore::Open(SqliteSessionStore::DefaultPath(data_dir), options.store);
    if (!store.ok()) return store.error();
    module->store_ = std::move(store).value();
  } else {
    auto store = OpenSessionStore({options.database_url, data_dir, options.station_name});
    if (!store.ok()) return store.error();
    module->store_ = std::move(store).value();
  }
  module->accounts_ = std::make_unique<Accounts>(*module->store_, options.accounts);
  module->service_ =
      std::make_unique<SessionService>(*module->store_, std::move(setup), options.service);
  spdlog::info("sessions: database {}, station '{}'", module->store_->Describe(),
               module->store_->station_name());
  module->retention_ = std::make_unique<RetentionJob>(*module->store_, options.retention,
                                                      [] { return core::SystemNowUs(); });
  return module;
}

void SessionsModule::Attach(server::StationServer& server) {
  AddSessionRoutes(server.router(), *accounts_, *service_, [&server] { return server.tool(); });
  SessionService* service = service_.get();
  // A session records the first tool of the set (the one the trainee is
  // scored on); other tools' poses are not its path.
  server.AddPoseObserver([service, &server](const core::PoseMessage& pose) {
    if (pose.tool == server.tool().name) service->OnPose(pose);
  });
  server.SetLiveMessageHandler(
      [service](const core::BrowserMessage& message) { service->OnBrowserMessage(message); });
  Accounts* accounts = accounts_.get();
  server.SetInstructorCheck(
      [accounts](const std::string& token) { return accounts->Authenticate(token).ok(); });
  // Trainee, task, instructor and metrics go to instructors' clients only.
  service_->SetEventListener([&server](const std::string& json_text) {
    auto event = core::ParseSessionEvent(json_text);
    server.BroadcastEvent(json_text, event.ok() ? core::EncodeRedacted(*event)
                                                : std::string(R"({"type":"session"})"));
  });
}

void SessionsModule::Detach() {
  if (auto id = service_->Running()) {
    if (auto stopped = service_->Stop(*id); !stopped.ok()) {
      spdlog::error("sessions: stopping session {} at shutdown: {}", *id, stopped.error().message);
    } else {
      spdlog::info("sessions: session {} stopped at shutdown", *id);
    }
  }
  service_->SetEventListener(nullptr);
}

}  // namespace station::server::sessions
