// Calibration service: jobs, accept and rollback over the history.
#include "server/setup/calibration_service.h"

#include <spdlog/spdlog.h>

#include <utility>

#include "calib/card.h"
#include "core/io/clock.h"
#include "core/io/file_io.h"
#include "server/setup/calibration_solvers.h"

namespace station::server::setup {

using nlohmann::json;

core::Status CalibrationServiceOptions::Validate() const {
  if (data_dir.empty()) return core::Fail("the set-up service needs a data folder");
  if (!calibration_in_force || !tool_in_force || !apply_calibration || !apply_tool || !broadcast) {
    return core::Fail(
        "the set-up service needs calibration_in_force, tool_in_force, apply_calibration, "
        "apply_tool and broadcast");
  }
  return core::OkStatus();
}

CalibrationService::CalibrationService(CalibrationServiceOptions options)
    : options_(std::move(options)), kept_(options_.data_dir / "intrinsics") {}

CalibrationService::~CalibrationService() = default;

core::Result<std::unique_ptr<CalibrationService>> CalibrationService::Create(
    CalibrationServiceOptions options) {
  STATION_RETURN_IF_ERROR(options.Validate());
  std::unique_ptr<CalibrationService> service(new CalibrationService(std::move(options)));
  auto store = CalibrationStore::Open(service->options_.data_dir / "calibration");
  if (!store.ok()) return store.error();
  service->store_ = std::move(*store);
  CalibrationService* self = service.get();
  service->runner_ = std::make_unique<JobRunner>(
      [self](const json& job) { self->Broadcast("job", job); }, service->options_.max_jobs_kept);
  return service;
}

void CalibrationService::Broadcast(const std::string& event, const json& body) const {
  json message = body;
  message["type"] = "calibration";
  message["event"] = event;
  options_.broadcast(message.dump());
}

core::Result<std::string> CalibrationService::Solve(const json& request) {
  SolveContext context;
  context.captures_dir = options_.data_dir / "captures";
  context.calibration = options_.calibration_in_force();
  context.tool = options_.tool_in_force();
  if (auto file = store_->CurrentFile(Slot::kCalibration))
    context.calibration_source = file->string();
  if (auto file = store_->CurrentFile(Slot::kTool)) context.tool_source = file->string();
  context.intrinsics = kept_.All();
  for (const auto& [name, file] : context.intrinsics) {
    context.intrinsics_paths[name] = kept_.PathOf(name).string();
  }
  context.default_frame = options_.default_frame;
  context.capture_recording = options_.capture_recording;
  context.live = options_.live;
  auto planned = PlanSolve(request, context);
  if (!planned.ok()) return planned.error();
  return runner_->Submit(planned->kind, std::move(planned->details), std::move(planned->work));
}

std::optional<json> CalibrationService::Job(const std::string& id) const {
  return runner_->JobJson(id);
}

core::Status CalibrationService::Cancel(const std::string& id) { return runner_->Cancel(id); }

core::Result<CalibrationEntry> CalibrationService::SaveEntry(const std::string& kind,
                                                             const std::string& job_id,
                                                             const JobOutput& output) {
  CalibrationEntry entry;
  entry.created_us = core::SystemNowUs();
  entry.id = store_->NewId(kind, entry.created_us);
  entry.kind = kind;
  entry.source_job = job_id;
  if (output.intrinsics) entry.camera = output.intrinsics->name;
  // The card as the CLI writes it beside its output.
  calib::CalibrationCard card = output.card;
  card.created_utc = UtcIso8601(entry.created_us);
  card.output = store_->FileOf(entry.id, output.output_name).string();
  const std::string card_text = calib::EncodeCard(card);
  entry.card = json::parse(card_text);
  return store_->Add(entry, {{output.output_name, output.output_contents},
                             {calib::CardPathFor(output.output_name).string(), card_text}});
}

// Puts `value` (what `entry` holds) in force and points the history at it.
// On failure what was in force stays, or is put back.
core::Status CalibrationService::PutInForce(const CalibrationEntry& entry, const JobOutput& value) {
  const Slot slot = *SlotOfKind(entry.kind);
  if (slot == Slot::kIntrinsics) return kept_.Put(*value.intrinsics);
  if (slot == Slot::kNone) return core::OkStatus();
  const auto previous_id = store_->Current(slot);
  json previous_card = nullptr;
  if (previous_id) {
    if (auto previous = store_->Find(*previous_id); previous.ok()) previous_card = previous->card;
  }
  if (slot == Slot::kCalibration) {
    const core::Calibration before = options_.calibration_in_force();
    STATION_RETURN_IF_ERROR(options_.apply_calibration(*value.calibration, entry.card));
    auto pointed = store_->SetCurrent(slot, entry.id);
    if (!pointed.ok()) {
      auto restored = options_.apply_calibration(before, previous_card);
      if (!restored.ok()) spdlog::error("set-up: cannot restore the calibration in force");
      return pointed.error();
    }
    return core::OkStatus();
  }
  const core::ToolDefinition before = options_.tool_in_force();
  STATION_RETURN_IF_ERROR(options_.apply_tool(*value.tool));
  auto pointed = store_->SetCurrent(slot, entry.id);
  if (!pointed.ok()) {
    if (!options_.apply_tool(before).ok())
      spdlog::error("set-up: cannot restore the tool in force");
    return pointed.error();
  }
  return core::OkStatus();
}

core::Result<CalibrationEntry> CalibrationService::Accept(const std::string& job_id) {
  std::lock_guard lock(accept_mutex_);
  auto finished = runner_->Output(job_id);
  if (!finished.ok()) return finished.error();
  if (finished->accepted_entry) return store_->Find(*finished->accepted_entry);
  const auto& derived_from = finished->output->derived_from;
  if (derived_from && core::EncodeCalibration(*derived_from) !=
                          core::EncodeCalibration(options_.calibration_in_force())) {
    return core::Conflict("job " + job_id + " (" + finished->kind +
                          ") was solved on a calibration that is no longer in force (" +
                          InForceSince() + "): accepting it would undo that one; run the " +
                          finished->kind + " solve again");
  }
  auto entry = SaveEntry(finished->kind, job_id, *finished->output);
  if (!entry.ok()) return entry.error();
  auto applied = PutInForce(*entry, *finished->output);
  if (!applied.ok()) {
    store_->Discard(entry->id);
    return applied.error();
  }
  runner_->MarkAccepted(job_id, entry->id);
  spdlog::info("set-up: accepted {} as {}", job_id, entry->id);
  Broadcast("accepted", {{"entry", EntryJson(*entry)}});
  return entry;
}

// Which calibration replaced the one a stale job was solved on: the history
// entry in force, by id, kind and time.
std::string CalibrationService::InForceSince() const {
  const auto id = store_->Current(Slot::kCalibration);
  if (!id) return "another was put in force since";
  auto entry = store_->Find(*id);
  if (!entry.ok()) return "calibration " + *id + " was put in force since";
  return "calibration " + entry->id + " (" + entry->kind + ", made " + entry->created_utc +
         ") was put in force since";
}

json CalibrationService::History() const {
  json entries = json::array();
  for (const auto& e : store_->Entries()) entries.push_back(EntryJson(e));
  auto pointer = [this](Slot slot) {
    auto id = store_->Current(slot);
    return id ? json(*id) : json(nullptr);
  };
  return {{"current", pointer(Slot::kCalibration)},
          {"current_tool", pointer(Slot::kTool)},
          {"entries", entries}};
}

core::Result<CalibrationEntry> CalibrationService::Rollback(const std::string& entry_id) {
  std::lock_guard lock(accept_mutex_);
  auto entry = store_->Find(entry_id);
  if (!entry.ok()) return entry.error();
  const std::filesystem::path file = store_->FileOf(entry->id, entry->files.front());
  JobOutput value;
  switch (*SlotOfKind(entry->kind)) {
    case Slot::kCalibration: {
      auto calibration = core::LoadCalibration(file);
      if (!calibration.ok()) return core::Internal(calibration.error().message);
      value.calibration = std::move(*calibration);
      break;
    }
    case Slot::kTool: {
      auto tool = core::LoadTool(file);
      if (!tool.ok()) return core::Internal(tool.error().message);
      value.tool = std::move(*tool);
      break;
    }
    case Slot::kIntrinsics: {
      auto intrinsics = core::LoadCameraIntrinsics(file);
      if (!intrinsics.ok()) return core::Internal(intrinsics.error().message);
      value.intrinsics = std::move(*intrinsics);
      break;
    }
    case Slot::kNone:
      return core::Fail("entry " + entry_id + " is a verification report: nothing to put in force");
  }
  STATION_RETURN_IF_ERROR(PutInForce(*entry, value));
  spdlog::info("set-up: rolled back to {}", entry->id);
  Broadcast("rolled_back", {{"entry", EntryJson(*entry)}});
  return entry;
}

core::Result<core::CameraIntrinsicsFile> CalibrationService::PutIntrinsics(
    const std::string& camera, const std::string& text) {
  if (!IsSafeId(camera)) {
    return core::Fail("bad camera name \"" + camera + "\": 1 to 64 of A-Z a-z 0-9 _ -");
  }
  auto file = core::ParseCameraIntrinsics(text, camera + ".cam.json");
  if (!file.ok()) return file.error();
  if (file->name != camera) {
    return core::Fail("the .cam.json is for camera '" + file->name + "', not '" + camera + "'");
  }
  STATION_RETURN_IF_ERROR(kept_.Put(*file));
  Broadcast("intrinsics", {{"camera", camera}});
  return file;
}

json CalibrationService::KeptIntrinsicsJson() const {
  json cameras = json::object();
  for (const auto& [name, file] : kept_.All()) {
    cameras[name] = json::parse(core::EncodeCameraIntrinsics(file));
  }
  return {{"cameras", cameras}};
}

}  // namespace station::server::setup
