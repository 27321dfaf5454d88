// Calibration history on disk: one folder per entry, written into a temp
// folder and renamed (a POSIX rename of a folder is atomic), and pointer
// files written with core::WriteFileAtomic.
#include "server/setup/calibration_store.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <ctime>
#include <set>

#include "core/io/data_folder.h"
#include "core/io/file_io.h"

namespace station::server::setup {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr const char* kEntryFile = "entry.json";

std::string UtcStamp(int64_t created_us, const char* format) {
  const std::time_t t = static_cast<std::time_t>(created_us / 1'000'000);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof(buf), format, &tm);
  return buf;
}

json EntryFileJson(const CalibrationEntry& e) {
  return {{"id", e.id},        {"created_utc", e.created_utc}, {"created_us", e.created_us},
          {"kind", e.kind},    {"source_job", e.source_job},   {"files", e.files},
          {"camera", e.camera}};
}

// An entry folder's entry.json and card, or why not.
core::Result<CalibrationEntry> ReadEntry(const fs::path& dir) {
  auto text = core::ReadTextFile(dir / kEntryFile, 1 << 20);
  if (!text.ok()) return text.error();
  const json j = json::parse(*text, nullptr, /*allow_exceptions=*/false);
  if (!j.is_object()) return core::Fail((dir / kEntryFile).string() + ": not a JSON object");
  CalibrationEntry e;
  try {
    e.id = j.at("id").get<std::string>();
    e.created_utc = j.at("created_utc").get<std::string>();
    e.created_us = j.at("created_us").get<int64_t>();
    e.kind = j.at("kind").get<std::string>();
    e.source_job = j.at("source_job").get<std::string>();
    e.files = j.at("files").get<std::vector<std::string>>();
    e.camera = j.value("camera", "");
  } catch (const json::exception& ex) {
    return core::Fail((dir / kEntryFile).string() + ": " + ex.what());
  }
  if (e.id != dir.filename().string() || !SlotOfKind(e.kind) || e.files.size() < 2) {
    return core::Fail((dir / kEntryFile).string() + ": not an entry of this folder");
  }
  auto card = core::ReadTextFile(dir / e.files[1], 1 << 20);
  if (!card.ok()) return card.error();
  e.card = json::parse(*card, nullptr, /*allow_exceptions=*/false);
  if (e.card.is_discarded()) return core::Fail((dir / e.files[1]).string() + ": not JSON");
  return e;
}

}  // namespace

std::string UtcIso8601(int64_t utc_us) { return UtcStamp(utc_us, "%Y-%m-%dT%H:%M:%SZ"); }

std::optional<Slot> SlotOfKind(const std::string& kind) {
  // "camera": one camera's pose re-solved from live sightings (drift watch).
  if (kind == "wand" || kind == "frame" || kind == "camera") return Slot::kCalibration;
  if (kind == "pivot") return Slot::kTool;
  if (kind == "intrinsics") return Slot::kIntrinsics;
  if (kind == "verify") return Slot::kNone;
  return std::nullopt;
}

bool IsSafeId(const std::string& id) {
  if (id.empty() || id.size() > 64) return false;
  return std::all_of(id.begin(), id.end(), [](char c) {
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' ||
           c == '-';
  });
}

json EntryJson(const CalibrationEntry& e) {
  json j{{"id", e.id},     {"created_utc", e.created_utc}, {"kind", e.kind},
         {"card", e.card}, {"source_job", e.source_job},   {"files", e.files}};
  if (!e.camera.empty()) j["camera"] = e.camera;
  return j;
}

CalibrationStore::CalibrationStore(fs::path root) : root_(std::move(root)) {}

core::Result<std::unique_ptr<CalibrationStore>> CalibrationStore::Open(fs::path root) {
  std::error_code ec;
  fs::create_directories(root, ec);
  if (!fs::is_directory(root, ec)) {
    return core::Internal("cannot create the calibration history folder '" + root.string() + "'");
  }
  std::unique_ptr<CalibrationStore> store(new CalibrationStore(root));
  for (const auto& item : fs::directory_iterator(root, ec)) {
    const std::string name = item.path().filename().string();
    if (!item.is_directory() || !IsSafeId(name)) continue;  // temp folders start with '.'
    auto entry = ReadEntry(item.path());
    if (!entry.ok()) {
      spdlog::warn("calibration history: skipping {}: {}", name, entry.error().message);
      continue;
    }
    store->entries_.emplace(entry->id, std::move(*entry));
  }
  for (Slot slot : {Slot::kCalibration, Slot::kTool}) {
    auto id = core::ReadTextFile(store->PointerPath(slot), 256);
    if (!id.ok()) continue;
    std::string text = *id;
    while (!text.empty() && (text.back() == '\n' || text.back() == ' ')) text.pop_back();
    if (store->entries_.count(text)) {
      store->current_[slot] = text;
    } else {
      spdlog::warn("calibration history: {} names unknown entry '{}'",
                   store->PointerPath(slot).string(), text);
    }
  }
  return store;
}

fs::path CalibrationStore::PointerPath(Slot slot) const {
  return root_ / (slot == Slot::kTool ? "current_tool" : "current");
}

std::string CalibrationStore::NewId(const std::string& kind, int64_t created_us) const {
  const std::string base = kind + "-" + UtcStamp(created_us, "%Y%m%d-%H%M%S");
  std::lock_guard lock(mutex_);
  std::string id = base;
  std::error_code ec;
  for (int n = 2; entries_.count(id) || fs::exists(root_ / id, ec); ++n) {
    id = base + "-" + std::to_string(n);
  }
  return id;
}

core::Result<CalibrationEntry> CalibrationStore::Add(CalibrationEntry entry,
                                                     const std::vector<EntryFile>& files) {
  STATION_CHECK(IsSafeId(entry.id) && SlotOfKind(entry.kind), "bad entry id or kind");
  entry.files.clear();
  for (const auto& f : files) entry.files.push_back(f.name);
  entry.created_utc = UtcIso8601(entry.created_us);
  const fs::path temp = root_ / ("." + entry.id + ".tmp");
  const fs::path final_dir = root_ / entry.id;
  std::error_code ec;
  fs::remove_all(temp, ec);
  auto fail = [&](const std::string& what) {
    fs::remove_all(temp, ec);
    return core::Internal("cannot save calibration entry " + entry.id + ": " + what);
  };
  if (!fs::create_directory(temp, ec)) return fail(ec.message());
  for (const auto& f : files) {
    auto written = core::WriteFileAtomic(temp / f.name, f.contents);
    if (!written.ok()) return fail(written.error().message);
  }
  auto meta = core::WriteFileAtomic(temp / kEntryFile, EntryFileJson(entry).dump(2) + "\n");
  if (!meta.ok()) return fail(meta.error().message);
  std::lock_guard lock(mutex_);
  if (fs::exists(final_dir, ec)) return fail("the folder exists already");
  fs::rename(temp, final_dir, ec);
  if (ec) return fail(ec.message());
  // The rename is durable once the parent folder's entry is on disk.
  if (auto synced = core::SyncFolder(final_dir.parent_path()); !synced.ok())
    spdlog::warn("calibration history: {}", synced.error().message);
  entries_[entry.id] = entry;
  return entry;
}

void CalibrationStore::Discard(const std::string& id) {
  std::lock_guard lock(mutex_);
  for (const auto& [slot, current] : current_) {
    STATION_CHECK(current != id, "discarding the entry in force");
  }
  entries_.erase(id);
  std::error_code ec;
  fs::remove_all(root_ / id, ec);
  if (ec) spdlog::error("calibration history: cannot remove {}: {}", id, ec.message());
}

core::Status CalibrationStore::SetCurrent(Slot slot, const std::string& id) {
  STATION_CHECK(slot == Slot::kCalibration || slot == Slot::kTool, "slot without a pointer");
  std::lock_guard lock(mutex_);
  if (!entries_.count(id)) return core::NotFound("no calibration entry '" + id + "'");
  auto written = core::WriteFileAtomic(PointerPath(slot), id + "\n");
  if (!written.ok()) return core::Internal(written.error().message);
  current_[slot] = id;
  return core::OkStatus();
}

std::optional<std::string> CalibrationStore::Current(Slot slot) const {
  std::lock_guard lock(mutex_);
  auto it = current_.find(slot);
  if (it == current_.end()) return std::nullopt;
  return it->second;
}

std::vector<CalibrationEntry> CalibrationStore::Entries() const {
  std::vector<CalibrationEntry> out;
  {
    std::lock_guard lock(mutex_);
    for (const auto& [id, e] : entries_) out.push_back(e);
  }
  std::sort(out.begin(), out.end(), [](const CalibrationEntry& a, const CalibrationEntry& b) {
    return a.created_us != b.created_us ? a.created_us > b.created_us : a.id > b.id;
  });
  return out;
}

core::Result<CalibrationEntry> CalibrationStore::Find(const std::string& id) const {
  std::lock_guard lock(mutex_);
  auto it = entries_.find(id);
  if (it == entries_.end()) return core::NotFound("no calibration entry '" + id + "'");
  return it->second;
}

fs::path CalibrationStore::FileOf(const std::string& id, const std::string& name) const {
  return root_ / id / name;
}

std::optional<fs::path> CalibrationStore::CurrentFile(Slot slot) const {
  std::lock_guard lock(mutex_);
  auto it = current_.find(slot);
  if (it == current_.end()) return std::nullopt;
  return root_ / it->second / entries_.at(it->second).files.front();
}

KeptIntrinsics::KeptIntrinsics(fs::path dir) : dir_(std::move(dir)) {}

fs::path KeptIntrinsics::PathOf(const std::string& camera) const {
  return dir_ / (camera + ".cam.json");
}

core::Status KeptIntrinsics::Put(const core::CameraIntrinsicsFile& file) {
  STATION_CHECK(IsSafeId(file.name), "unsafe camera name");
  std::lock_guard lock(mutex_);
  std::error_code ec;
  fs::create_directories(dir_, ec);
  auto written = core::WriteFileAtomic(PathOf(file.name), core::EncodeCameraIntrinsics(file));
  if (!written.ok()) return core::Internal(written.error().message);
  return core::OkStatus();
}

std::optional<core::CameraIntrinsicsFile> KeptIntrinsics::Get(const std::string& camera) const {
  STATION_CHECK(IsSafeId(camera), "unsafe camera name");
  std::lock_guard lock(mutex_);
  std::error_code ec;
  if (!fs::exists(PathOf(camera), ec)) return std::nullopt;
  auto file = core::LoadCameraIntrinsics(PathOf(camera));
  if (!file.ok()) {
    spdlog::warn("kept intrinsics: {}", file.error().message);
    return std::nullopt;
  }
  return *file;
}

std::map<std::string, core::CameraIntrinsicsFile> KeptIntrinsics::All() const {
  std::set<std::string> names;
  {
    std::error_code ec;
    std::lock_guard lock(mutex_);
    for (const auto& item : fs::directory_iterator(dir_, ec)) {
      const std::string name = item.path().filename().string();
      constexpr std::string_view kSuffix = ".cam.json";
      if (name.size() > kSuffix.size() && name.ends_with(kSuffix)) {
        names.insert(name.substr(0, name.size() - kSuffix.size()));
      }
    }
  }
  std::map<std::string, core::CameraIntrinsicsFile> out;
  for (const auto& name : names) {
    if (!IsSafeId(name)) continue;
    if (auto file = Get(name)) out.emplace(name, std::move(*file));
  }
  return out;
}

}  // namespace station::server::setup
