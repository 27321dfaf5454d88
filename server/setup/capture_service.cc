// The capture service: the recording's writer thread, its index and the
// board stills.
#include "server/setup/capture_service.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <ctime>
#include <fstream>
#include <opencv2/imgcodecs.hpp>

#include "core/io/clock.h"
#include "core/io/data_folder.h"
#include "core/io/file_io.h"

namespace station::server::setup {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr size_t kMaxLabelChars = 64;
constexpr size_t kMaxIds = 64;
constexpr size_t kMaxNameChars = 64;
constexpr size_t kMaxIndexBytes = size_t{64} << 20;
// Pose latencies kept per capture: 10 minutes at 100 poses/s.
constexpr size_t kMaxPoseLatencies = 60'000;

// Ids, camera names and file names: [A-Za-z0-9_-], 1..64 characters.
bool SafeName(const std::string& s) {
  if (s.empty() || s.size() > kMaxNameChars) return false;
  return std::all_of(s.begin(), s.end(), [](unsigned char c) {
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' ||
           c == '-';
  });
}

// UTC wall time `system_us` as "2026-12-17T10:45:12Z" (iso) or "20261217-104512".
std::string UtcText(int64_t system_us, bool iso) {
  const std::time_t t = static_cast<std::time_t>(system_us / 1'000'000);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char out[32];
  std::strftime(out, sizeof out, iso ? "%Y-%m-%dT%H:%M:%SZ" : "%Y%m%d-%H%M%S", &tm);
  return out;
}

// The media type without parameters, lower case ("image/png; x=y" -> "image/png").
std::string MediaType(const std::string& content_type) {
  std::string t = content_type.substr(0, content_type.find(';'));
  t.erase(std::remove_if(t.begin(), t.end(), [](unsigned char c) { return std::isspace(c); }),
          t.end());
  std::transform(t.begin(), t.end(), t.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return t;
}

bool HasPrefix(const std::string& body, std::string_view magic) {
  return body.size() >= magic.size() && std::string_view(body).substr(0, magic.size()) == magic;
}

// Truncates a recording to its last whole line (a crash may leave half a line).
core::Status TruncateToLastLine(const fs::path& path) {
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  if (!in) return core::Fail("cannot read '" + path.string() + "'");
  const std::streamoff size = in.tellg();
  std::streamoff keep = size;
  char c = 0;
  while (keep > 0) {
    in.seekg(keep - 1);
    in.get(c);
    if (c == '\n') break;
    --keep;
  }
  in.close();
  std::error_code ec;
  fs::resize_file(path, static_cast<uintmax_t>(keep), ec);
  if (ec) return core::Fail("cannot truncate '" + path.string() + "': " + ec.message());
  return core::OkStatus();
}

}  // namespace

core::Status CaptureServiceOptions::Validate() const {
  if (data_dir.empty()) return core::Fail("captures: data_dir must be set");
  if (!(default_max_duration_s > 0) || !(max_duration_limit_s >= default_max_duration_s))
    return core::Fail("captures: need 0 < default_max_duration_s <= max_duration_limit_s");
  if (max_bytes < 1024) return core::Fail("captures: max_bytes must be >= 1024");
  if (max_still_bytes < 1024) return core::Fail("captures: max_still_bytes must be >= 1024");
  if (queue_frames < 1) return core::Fail("captures: queue_frames must be >= 1");
  if (progress_period_ms < 10) return core::Fail("captures: progress_period_ms must be >= 10");
  if (grid_cols < 1 || grid_rows < 1 || grid_cols * grid_rows > 4096)
    return core::Fail("captures: the grid needs 1..4096 cells");
  if (!(workspace_mm > 0)) return core::Fail("captures: workspace_mm must be > 0");
  return core::OkStatus();
}

core::Result<CaptureRequest> ParseCaptureRequest(const json& body) {
  if (!body.is_object()) return core::Fail("the request body must be a JSON object");
  CaptureRequest r;
  auto kind = body.find("kind");
  if (kind == body.end() || !kind->is_string())
    return core::Fail(
        "field \"kind\": expected \"wand\", \"frame\", \"pivot\", \"verify\" or "
        "\"board\"");
  auto parsed = ParseCaptureKind(kind->get<std::string>());
  if (!parsed)
    return core::Fail("field \"kind\": unknown kind \"" + kind->get<std::string>() +
                      "\" (expected wand, frame, pivot, verify or board)");
  r.kind = *parsed;
  if (auto d = body.find("max_duration_s"); d != body.end() && !d->is_null()) {
    if (!d->is_number() || !(d->get<double>() > 0))
      return core::Fail("field \"max_duration_s\": expected a number of seconds > 0");
    r.max_duration_s = d->get<double>();
  }
  if (auto ids = body.find("ids"); ids != body.end() && !ids->is_null()) {
    if (!ids->is_array() || ids->size() > kMaxIds)
      return core::Fail("field \"ids\": expected an array of at most 64 marker ids");
    for (const auto& id : *ids) {
      if (!id.is_number_integer() || id.get<int64_t>() < 0 || id.get<int64_t>() > 1'000'000)
        return core::Fail("field \"ids\": marker ids are integers >= 0");
      r.ids.push_back(id.get<int>());
    }
    if (r.kind == CaptureKind::kWand && (r.ids.size() != 2 || r.ids[0] == r.ids[1]))
      return core::Fail("field \"ids\": a wand has two different end ids");
  }
  if (auto label = body.find("label"); label != body.end() && !label->is_null()) {
    if (!label->is_string()) return core::Fail("field \"label\": expected a string");
    r.label = label->get<std::string>();
    if (r.label.size() > kMaxLabelChars)
      return core::Fail("field \"label\": at most 64 characters");
    if (std::any_of(r.label.begin(), r.label.end(), [](unsigned char c) { return c < 0x20; }))
      return core::Fail("field \"label\": no control characters");
  }
  return r;
}

// One capture as listed (and kept in the index).
struct CaptureService::Record {
  std::string id;
  CaptureKind kind = CaptureKind::kWand;
  std::string label;
  std::vector<int> ids;
  bool recording = true;
  std::string stop_reason;  // "" while recording
  std::string error;        // a write failure, if any
  int64_t started_system_us = 0;
  double max_duration_s = 0;
  double duration_s = 0;
  int64_t frames = 0;
  int64_t bytes = 0;
  int64_t dropped_frames = 0;  // the writer's queue was full
  json progress = json::object();
  std::map<std::string, std::vector<std::string>> stills;
  int64_t poses = 0;                         // visible poses produced while recording
  std::vector<int64_t> pose_latencies_us;    // theirs, until Finish writes them
  std::vector<int64_t> server_latencies_us;  // the server's part of each (latency_us)
};

// The recording in progress; its file and progress belong to the writer thread.
struct CaptureService::Active {
  Active(Record* r, CaptureProgress p) : record(r), progress(std::move(p)) {}
  Record* record;
  CaptureProgress progress;
  std::ofstream out;
  fs::path part_path, final_path;
  int64_t started_us = 0;
  int64_t deadline_us = 0;
  int64_t next_tick_us = 0;
  int64_t frames = 0;
  int64_t bytes = 0;
  std::map<std::string, std::optional<std::pair<int, int>>> image_sizes;
};

CaptureService::CaptureService(CaptureServiceOptions options, CaptureHooks hooks)
    : options_(std::move(options)), hooks_(std::move(hooks)) {}

CaptureService::~CaptureService() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    quit_ = true;
  }
  wake_.notify_all();
  if (writer_.joinable()) writer_.join();
}

CaptureProgressOptions CaptureService::ProgressOptions(CaptureKind kind,
                                                       const std::vector<int>& ids,
                                                       const std::string& label) const {
  CaptureProgressOptions o;
  o.kind = kind == CaptureKind::kVerify && label == "wand" ? CaptureKind::kWand : kind;
  o.ids = ids;
  o.grid_cols = options_.grid_cols;
  o.grid_rows = options_.grid_rows;
  o.workspace_mm = options_.workspace_mm;
  return o;
}

int64_t CaptureService::SteadyNow() const {
  return hooks_.steady_now_us ? hooks_.steady_now_us() : core::SteadyNowUs();
}
int64_t CaptureService::SystemNow() const {
  return hooks_.system_now_us ? hooks_.system_now_us() : core::SystemNowUs();
}

core::Status CaptureService::Open() {
  STATION_RETURN_IF_ERROR(options_.Validate());
  std::error_code ec;
  fs::create_directories(captures_dir(), ec);
  if (ec) return core::Fail("cannot create '" + captures_dir().string() + "': " + ec.message());
  STATION_RETURN_IF_ERROR(LoadIndex());
  std::lock_guard<std::mutex> lock(mu_);
  if (opened_) return core::Fail("captures: already open");
  opened_ = true;
  writer_ = std::thread([this] { Run(); });
  return core::OkStatus();
}

std::string CaptureService::NewIdLocked(CaptureKind kind) const {
  const std::string base = ToString(kind) + "-" + UtcText(SystemNow(), false);
  std::string id = base;
  for (int n = 2;; ++n) {
    const bool taken =
        std::any_of(records_.begin(), records_.end(), [&](const auto& r) { return r->id == id; });
    std::error_code ec;
    if (!taken && !fs::exists(captures_dir() / (id + ".jsonl"), ec) &&
        !fs::exists(captures_dir() / id, ec))
      return id;
    id = base + "-" + std::to_string(n);
  }
}

json CaptureService::RecordJsonLocked(const Record& r) const {
  json out = {{"id", r.id},
              {"kind", ToString(r.kind)},
              {"label", r.label},
              {"ids", r.ids},
              {"state", r.recording ? "recording" : "stopped"},
              {"stop_reason", r.stop_reason.empty() ? json(nullptr) : json(r.stop_reason)},
              {"started_utc", UtcText(r.started_system_us, true)},
              {"started_us", r.started_system_us},
              {"max_duration_s", r.max_duration_s},
              {"duration_s", r.duration_s},
              {"frames", r.frames},
              {"bytes", r.bytes},
              {"dropped_frames", r.dropped_frames},
              {"path", "captures/" + r.id + ".jsonl"},
              {"cameras", r.progress.value("cameras", json::object())},
              {"samples_multi", r.progress.value("samples_multi", 0)},
              {"volume_coverage", r.progress.value("volume_coverage", json(nullptr))},
              {"poses", r.poses}};
  if (!r.error.empty()) out["error"] = r.error;
  if (r.kind == CaptureKind::kBoard) {
    // A board capture's samples are its stills.
    out["stills"] = r.stills;
    for (const auto& [camera, files] : r.stills) {
      json& c = out["cameras"][camera];
      if (!c.contains("frames")) c = {{"frames", 0}, {"coverage", nullptr}, {"grid", nullptr}};
      c["samples"] = files.size();
    }
  }
  return out;
}

CaptureService::Record* CaptureService::FindLocked(const std::string& id) const {
  for (const auto& r : records_) {
    if (r->id == id) return r.get();
  }
  return nullptr;
}

void CaptureService::Broadcast(const json& capture) const {
  if (!hooks_.broadcast) return;
  json message = capture;
  message["type"] = "capture";
  hooks_.broadcast(message.dump());
}

// ---- index ----

core::Status CaptureService::SaveIndex() const {
  std::lock_guard<std::mutex> index_lock(index_mu_);
  json list = json::array();
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (const auto& r : records_) list.push_back(RecordJsonLocked(*r));
  }
  auto st = core::WriteFileAtomic(captures_dir() / "index.json",
                                  json{{"captures", std::move(list)}}.dump(1));
  if (!st.ok()) spdlog::error("captures: {}", st.error().message);
  return st;
}

namespace {

// A record of the index; nullopt (and a warning) for a damaged entry.
template <typename Record>
std::optional<Record> RecordFromJson(const json& j) {
  Record r;
  try {
    r.id = j.at("id").get<std::string>();
    auto kind = ParseCaptureKind(j.at("kind").get<std::string>());
    if (!SafeName(r.id) || !kind) return std::nullopt;
    r.kind = *kind;
    r.label = j.value("label", "");
    r.ids = j.value("ids", std::vector<int>{});
    r.recording = j.value("state", "stopped") == "recording";
    if (j.contains("stop_reason") && j["stop_reason"].is_string())
      r.stop_reason = j["stop_reason"].get<std::string>();
    r.error = j.value("error", "");
    r.started_system_us = j.value("started_us", int64_t{0});
    r.max_duration_s = j.value("max_duration_s", 0.0);
    r.duration_s = j.value("duration_s", 0.0);
    r.frames = j.value("frames", int64_t{0});
    r.bytes = j.value("bytes", int64_t{0});
    r.dropped_frames = j.value("dropped_frames", int64_t{0});
    r.poses = j.value("poses", int64_t{0});
    r.progress = {{"cameras", j.value("cameras", json::object())},
                  {"samples_multi", j.value("samples_multi", 0)},
                  {"volume_coverage", j.value("volume_coverage", json(nullptr))}};
    if (r.kind == CaptureKind::kBoard) {
      r.stills = j.value("stills", std::map<std::string, std::vector<std::string>>{});
    }
  } catch (const json::exception&) {
    return std::nullopt;
  }
  return r;
}

}  // namespace

core::Status CaptureService::LoadIndex() {
  const fs::path path = captures_dir() / "index.json";
  std::error_code ec;
  if (!fs::exists(path, ec)) return core::OkStatus();
  auto text = core::ReadTextFile(path, kMaxIndexBytes);
  if (!text.ok()) return text.error();
  const json doc = json::parse(*text, nullptr, /*allow_exceptions=*/false);
  if (doc.is_discarded() || !doc.contains("captures") || !doc["captures"].is_array())
    return core::Fail("'" + path.string() + "': expected {\"captures\":[...]}");
  bool recovered = false;
  for (const auto& entry : doc["captures"]) {  // oldest first, as saved
    auto record = RecordFromJson<Record>(entry);
    if (!record) {
      spdlog::warn("captures: skipping a damaged entry of '{}'", path.string());
      continue;
    }
    if (record->recording) {
      RecoverInterrupted(*record);
      recovered = true;
    }
    records_.push_back(std::make_unique<Record>(std::move(*record)));
  }
  if (recovered) return SaveIndex();
  return core::OkStatus();
}

// A capture the server did not stop (it crashed): its whole lines are kept
// and counted again.
void CaptureService::RecoverInterrupted(Record& record) const {
  record.recording = false;
  record.stop_reason = "interrupted";
  const fs::path part = captures_dir() / (record.id + ".jsonl.part");
  const fs::path final_path = captures_dir() / (record.id + ".jsonl");
  std::error_code ec;
  if (fs::exists(part, ec)) {
    auto st = TruncateToLastLine(part);
    if (st.ok()) fs::rename(part, final_path, ec);
    if (!st.ok() || ec) {
      record.error =
          st.ok() ? "cannot rename '" + part.string() + "': " + ec.message() : st.error().message;
      return;
    }
  }
  auto frames = core::LoadFrameRecording(final_path);
  if (!frames.ok()) {
    record.error = frames.error().message;
    return;
  }
  CaptureProgress progress(ProgressOptions(record.kind, record.ids, record.label), std::nullopt);
  for (const auto& f : *frames)
    progress.AddFrame(f, hooks_.image_size ? hooks_.image_size(f.camera) : std::nullopt);
  progress.Settle(true);
  record.frames = static_cast<int64_t>(frames->size());
  record.bytes = static_cast<int64_t>(fs::file_size(final_path, ec));
  record.progress = progress.ToJson();
  spdlog::warn("captures: '{}' was interrupted; kept {} frames", record.id, record.frames);
}

// ---- start, stop, queries ----

core::Result<json> CaptureService::Start(const CaptureRequest& request) {
  const double max_s = request.max_duration_s.value_or(options_.default_max_duration_s);
  if (!(max_s > 0) || max_s > options_.max_duration_limit_s) {
    return core::Fail("max_duration_s must be > 0 and <= " +
                      std::to_string(static_cast<int>(options_.max_duration_limit_s)));
  }
  if (request.kind == CaptureKind::kWand && !request.ids.empty() &&
      (request.ids.size() != 2 || request.ids[0] == request.ids[1]))
    return core::Fail("a wand has two different end ids");
  // The hook may take the server's locks: called before ours.
  std::optional<core::Calibration> calibration =
      hooks_.calibration ? hooks_.calibration() : std::nullopt;
  json out;
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (!opened_) return core::Unavailable("captures: the service is not open");
    if (active_) {
      return core::Conflict("capture '" + active_->record->id +
                            "' is recording; stop it before starting another");
    }
    auto record = std::make_unique<Record>();
    record->id = NewIdLocked(request.kind);
    record->kind = request.kind;
    record->label = request.label;
    record->ids = request.ids;
    record->started_system_us = SystemNow();
    record->max_duration_s = max_s;
    auto active = std::make_unique<Active>(
        record.get(),
        CaptureProgress(ProgressOptions(request.kind, request.ids, request.label), calibration));
    record->progress = active->progress.ToJson();
    active->part_path = captures_dir() / (record->id + ".jsonl.part");
    active->final_path = captures_dir() / (record->id + ".jsonl");
    active->out.open(active->part_path, std::ios::binary | std::ios::trunc);
    if (!active->out) return core::Internal("cannot create '" + active->part_path.string() + "'");
    active->started_us = SteadyNow();
    active->deadline_us = active->started_us + static_cast<int64_t>(max_s * 1e6);
    active->next_tick_us = active->started_us + options_.progress_period_ms * 1000;
    out = RecordJsonLocked(*record);
    records_.push_back(std::move(record));
    active_ = std::move(active);
    accepting_ = true;
  }
  wake_.notify_all();
  (void)SaveIndex();
  Broadcast(out);
  spdlog::info("captures: '{}' recording ({} s at most)", out["id"].get<std::string>(), max_s);
  return out;
}

core::Result<json> CaptureService::Stop(const std::string& id) {
  std::unique_lock<std::mutex> lock(mu_);
  Record* record = FindLocked(id);
  if (!record) return core::NotFound("no capture '" + id + "'");
  if (record->recording) {
    stop_requested_ = true;
    wake_.notify_all();
    finished_.wait(lock, [this, record] { return !record->recording && !finishing_; });
  }
  return RecordJsonLocked(*record);
}

core::Result<json> CaptureService::Get(const std::string& id) const {
  std::lock_guard<std::mutex> lock(mu_);
  const Record* record = FindLocked(id);
  if (!record) return core::NotFound("no capture '" + id + "'");
  return RecordJsonLocked(*record);
}

json CaptureService::List() const {
  std::lock_guard<std::mutex> lock(mu_);
  json list = json::array();
  for (auto it = records_.rbegin(); it != records_.rend(); ++it)
    list.push_back(RecordJsonLocked(**it));
  return {{"captures", std::move(list)}};
}

core::Result<CaptureInfo> CaptureService::Find(const std::string& id) const {
  std::lock_guard<std::mutex> lock(mu_);
  const Record* record = FindLocked(id);
  if (!record) return core::NotFound("no capture '" + id + "'");
  CaptureInfo info;
  info.id = record->id;
  info.kind = record->kind;
  info.recording = record->recording;
  info.recording_path = captures_dir() / (record->id + ".jsonl");
  info.ids = record->ids;
  info.label = record->label;
  for (const auto& [camera, files] : record->stills) {
    for (const auto& f : files) info.stills[camera].push_back(captures_dir() / record->id / f);
  }
  return info;
}

// ---- the writer thread ----

void CaptureService::OnFrame(const std::string& camera, const core::FrameMessage& frame,
                             int64_t receipt_us) {
  if (!accepting_.load(std::memory_order_relaxed)) return;
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (!active_ || stop_requested_) return;
    if (queue_.size() >= options_.queue_frames) {
      ++active_->record->dropped_frames;
      return;
    }
    queue_.push_back({frame, receipt_us});
    if (queue_.back().frame.camera.empty()) queue_.back().frame.camera = camera;
  }
  wake_.notify_one();
}

void CaptureService::OnPose(const core::PoseMessage& pose, int64_t produced_system_us) {
  if (!pose.visible || !accepting_.load(std::memory_order_relaxed)) return;
  std::lock_guard<std::mutex> lock(mu_);
  if (!active_ || stop_requested_) return;
  Record& r = *active_->record;
  ++r.poses;
  if (r.pose_latencies_us.size() < kMaxPoseLatencies) {
    r.pose_latencies_us.push_back(produced_system_us - pose.t_us);
    r.server_latencies_us.push_back(pose.latency_us);
  }
}

void CaptureService::Run() {
  std::unique_lock<std::mutex> lock(mu_);
  while (true) {
    Active* active = active_.get();
    if (quit_ && !active) return;
    if (active && queue_.empty() && !stop_requested_ && !quit_) {
      const int64_t until = std::min(active->next_tick_us, active->deadline_us);
      const int64_t wait_us =
          std::clamp<int64_t>(until - SteadyNow(), 1000, options_.progress_period_ms * 1000);
      wake_.wait_for(lock, std::chrono::microseconds(wait_us),
                     [this] { return quit_ || stop_requested_ || !queue_.empty(); });
    } else if (!active) {
      wake_.wait(lock, [this] { return quit_ || active_ != nullptr; });
      continue;
    }
    std::deque<QueuedFrame> batch;
    batch.swap(queue_);
    const bool stop = stop_requested_, quit = quit_;
    lock.unlock();
    bool live = WriteBatch(*active, batch);
    if (live && SteadyNow() >= active->deadline_us) {
      Finish(*active, "max_duration");
      live = false;
    }
    if (live && (stop || quit)) {
      Finish(*active, quit ? "shutdown" : "requested");
      live = false;
    }
    if (live && SteadyNow() >= active->next_tick_us) Publish(*active);
    lock.lock();
  }
}

bool CaptureService::WriteBatch(Active& a, std::deque<QueuedFrame>& batch) {
  for (const QueuedFrame& item : batch) {
    if (item.receipt_us > a.deadline_us) {
      Finish(a, "max_duration");
      return false;
    }
    std::string line = core::Encode(item.frame);
    line += '\n';
    if (static_cast<size_t>(a.bytes) + line.size() > options_.max_bytes) {
      Finish(a, "max_bytes");
      return false;
    }
    a.out.write(line.data(), static_cast<std::streamsize>(line.size()));
    if (!a.out) {
      Finish(a, "error", "cannot write '" + a.part_path.string() + "'");
      return false;
    }
    a.bytes += static_cast<int64_t>(line.size());
    ++a.frames;
    auto& size = a.image_sizes[item.frame.camera];
    if (!size && hooks_.image_size) size = hooks_.image_size(item.frame.camera);
    a.progress.AddFrame(item.frame, size);
  }
  if (!batch.empty()) a.out.flush();
  return true;
}

void CaptureService::Publish(Active& a) {
  a.progress.Settle(false);
  const int64_t now = SteadyNow();
  while (a.next_tick_us <= now) a.next_tick_us += options_.progress_period_ms * 1000;
  json out;
  {
    std::lock_guard<std::mutex> lock(mu_);
    Record& r = *a.record;
    r.frames = a.frames;
    r.bytes = a.bytes;
    r.duration_s = static_cast<double>(now - a.started_us) / 1e6;
    r.progress = a.progress.ToJson();
    out = RecordJsonLocked(r);
  }
  Broadcast(out);
}

void CaptureService::Finish(Active& a, const std::string& reason, const std::string& error) {
  a.out.flush();
  a.out.close();
  a.progress.Settle(true);
  std::string why = error;
  std::error_code ec;
  fs::rename(a.part_path, a.final_path, ec);
  if (ec && why.empty()) why = "cannot rename '" + a.part_path.string() + "': " + ec.message();
  if (auto synced = core::SyncFolder(a.final_path.parent_path()); !synced.ok() && why.empty())
    why = synced.error().message;  // the rename may not survive a power cut
  const int64_t now = SteadyNow();
  json out;
  std::vector<int64_t> latencies, server_latencies;
  {
    std::lock_guard<std::mutex> lock(mu_);
    Record& r = *a.record;
    r.recording = false;
    r.stop_reason = why.empty() || reason != "requested" ? reason : "error";
    r.error = why;
    r.frames = a.frames;
    r.bytes = a.bytes;
    r.duration_s = static_cast<double>(std::min(now, a.deadline_us) - a.started_us) / 1e6;
    r.progress = a.progress.ToJson();
    out = RecordJsonLocked(r);
    latencies.swap(r.pose_latencies_us);
    server_latencies.swap(r.server_latencies_us);
    accepting_ = false;
    stop_requested_ = false;
    queue_.clear();
    active_.reset();  // `a` is gone from here on
    finishing_ = true;
  }
  if (out["kind"] != "board")
    SaveLatencies(out["id"].get<std::string>(), latencies, server_latencies);
  (void)SaveIndex();
  Broadcast(out);
  {
    // Stop() answers once the index and the last message are out.
    std::lock_guard<std::mutex> lock(mu_);
    finishing_ = false;
  }
  finished_.notify_all();
  spdlog::info("captures: '{}' stopped ({}): {} frames, {} bytes", out["id"].get<std::string>(),
               out["stop_reason"].get<std::string>(), out["frames"].get<int64_t>(),
               out["bytes"].get<int64_t>());
}

// What the latency test reads (calibration_solvers.cc, LoadPoseLatencies).
void CaptureService::SaveLatencies(const std::string& id, const std::vector<int64_t>& latencies_us,
                                   const std::vector<int64_t>& server_latencies_us) const {
  const json doc = {
      {"measured",
       "per visible pose: the server's wall-clock time when the tracking pipeline produced it "
       "minus its capture instant (the agents' frame timestamps, on the server clock); "
       "server_latencies_us: the server's part of each, from reading the instant's last frame "
       "to the pose (its latency_us)"},
      {"latencies_us", latencies_us},
      {"server_latencies_us", server_latencies_us}};
  auto st = core::WriteFileAtomic(captures_dir() / (id + ".latency.json"), doc.dump());
  if (!st.ok()) spdlog::error("captures: {}", st.error().message);
}

// ---- board stills ----

core::Result<std::string> CaptureService::RequestStill(const std::string& id,
                                                       const std::string& camera) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    const Record* record = FindLocked(id);
    if (!record) return core::NotFound("no capture '" + id + "'");
    if (record->kind != CaptureKind::kBoard)
      return core::Fail("capture '" + id + "' is a " + ToString(record->kind) +
                        " capture; stills belong to board captures");
  }
  if (!SafeName(camera) || !hooks_.image_size || !hooks_.image_size(camera))
    return core::NotFound("unknown camera '" + camera + "'");
  if (!hooks_.send_to_agent) return core::Unavailable("no agent link to ask for a still");
  const std::string upload = "/api/captures/" + id + "/stills/" + camera;
  STATION_RETURN_IF_ERROR(hooks_.send_to_agent(
      camera, json{{"type", "still"}, {"capture", id}, {"upload", upload}}.dump()));
  return upload;
}

core::Result<std::string> CaptureService::SaveStill(const std::string& id,
                                                    const std::string& camera,
                                                    const std::string& content_type,
                                                    const std::string& body) {
  if (body.size() > options_.max_still_bytes) {
    return core::Fail("the still is " + std::to_string(body.size()) + " bytes, over the " +
                      std::to_string(options_.max_still_bytes >> 20) + " MiB limit for one still");
  }
  {
    std::lock_guard<std::mutex> lock(mu_);
    const Record* record = FindLocked(id);
    if (!record) return core::NotFound("no capture '" + id + "'");
    if (record->kind != CaptureKind::kBoard)
      return core::Fail("capture '" + id + "' is a " + ToString(record->kind) +
                        " capture; stills belong to board captures");
  }
  const auto size =
      SafeName(camera) && hooks_.image_size ? hooks_.image_size(camera) : std::nullopt;
  if (!size) return core::NotFound("unknown camera '" + camera + "'");
  const std::string type = MediaType(content_type);
  const bool png = type == "image/png";
  if (!png && type != "image/jpeg")
    return core::Fail("Content-Type must be image/png or image/jpeg, got '" + content_type + "'");
  if (png ? !HasPrefix(body, "\x89PNG\r\n\x1a\n") : !HasPrefix(body, "\xff\xd8\xff"))
    return core::Fail(std::string("the body is not a ") + (png ? "PNG" : "JPEG") + " image");
  const std::vector<uchar> bytes(body.begin(), body.end());
  const cv::Mat image = cv::imdecode(bytes, cv::IMREAD_UNCHANGED);
  if (image.empty()) return core::Fail("the image cannot be decoded");
  if (image.cols != size->first || image.rows != size->second) {
    return core::Fail("the still is " + std::to_string(image.cols) + "x" +
                      std::to_string(image.rows) + " but camera '" + camera + "' streams " +
                      std::to_string(size->first) + "x" + std::to_string(size->second));
  }
  // One upload at a time: the number is chosen and the file written together.
  std::lock_guard<std::mutex> still_lock(still_mu_);
  const fs::path dir = captures_dir() / id;
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) return core::Internal("cannot create '" + dir.string() + "': " + ec.message());
  std::string name;
  for (int n = 1;; ++n) {
    char buf[16];
    std::snprintf(buf, sizeof buf, "%04d", n);
    // Numbered across both types: left-0001.png, left-0002.jpg.
    const std::string stem = camera + "-" + buf;
    name = stem + (png ? ".png" : ".jpg");
    if (!fs::exists(dir / (stem + ".png"), ec) && !fs::exists(dir / (stem + ".jpg"), ec)) break;
  }
  if (auto st = core::WriteFileAtomic(dir / name, body); !st.ok())
    return core::Internal(st.error().message);
  json out;
  {
    std::lock_guard<std::mutex> lock(mu_);
    Record* record = FindLocked(id);
    record->stills[camera].push_back(name);
    out = RecordJsonLocked(*record);
  }
  (void)SaveIndex();
  Broadcast(out);
  return name;
}

}  // namespace station::server::setup
