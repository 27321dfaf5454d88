// Live registration: tip capture per fiducial, paired-point solve.
#include "server/registration/registration_service.h"

#include <spdlog/spdlog.h>

#include <cmath>
#include <filesystem>
#include <utility>

#include "core/io/clock.h"
#include "core/io/file_io.h"
#include "core/json_doc.h"
#include "core/registration.h"
#include "server/registration/slicer_files.h"

namespace station::server::registration {

namespace fs = std::filesystem;
using core::Fail;

namespace {

constexpr int64_t kTipHistoryUs = 1'000'000;

}  // namespace

RegistrationService::RegistrationService(std::vector<Fiducial> fiducials, RegistrationState initial,
                                         OnChange on_change, RegistrationServiceOptions options)
    : fiducials_(std::move(fiducials)),
      on_change_(std::move(on_change)),
      options_(options),
      current_(std::move(initial)) {
  AnchorInForce();
}

void RegistrationService::AnchorInForce() {
  const core::Registration& r = current_.registration;
  if (r.ct_from_reference || current_.source == RegistrationSource::kDefault) {
    reference_.Anchor(r.ct_from_reference, r.ct_from_world);  // the default is not measured
    return;
  }
  reference_.AnchorAtNextPose(r.ct_from_world);
  if (reference_.anchor_pending()) {
    spdlog::info(
        "registration: the {} registration has no ct_from_reference: it is anchored to the "
        "reference '{}' when that is first seen (the phantom taken to lie where the "
        "registration put it)",
        SourceName(current_.source), reference_.tool());
  }
}

const char* RegistrationService::SourceName(RegistrationSource source) {
  switch (source) {
    case RegistrationSource::kDefault:
      return "default";
    case RegistrationSource::kFile:
      return "file";
    case RegistrationSource::kSolved:
      return "solved";
  }
  return "default";
}

namespace {

// registration.json content of a state plus "source"; the default placement
// was not measured, so it has no FRE.
nlohmann::json StateJson(const RegistrationState& state) {
  nlohmann::json out = core::RegistrationToJson(state.registration);
  out["source"] = RegistrationService::SourceName(state.source);
  if (state.source == RegistrationSource::kDefault) out["fre_mm"] = nullptr;
  return out;
}

}  // namespace

const Fiducial* RegistrationService::Find(int id) const {
  for (const auto& f : fiducials_) {
    if (f.id == id) return &f;
  }
  return nullptr;
}

void RegistrationService::OnPose(const core::PoseMessage& pose, int64_t now_us) {
  std::lock_guard lock(mutex_);
  if (pose.visible) {
    TipSample sample{now_us, pose.t_us, pose.tip, std::nullopt};
    // The tip on the phantom, through the reference's visible pose of the
    // same instant: here when it came first, else OnReferencePose adds it.
    if (reference_.defined() && reference_.last_visible_capture_us() == pose.t_us)
      sample.in_reference = reference_.world_from_ref()->Inverse() * pose.tip;
    tips_.push_back(sample);
  }
  while (!tips_.empty() && tips_.front().received_us < now_us - kTipHistoryUs) tips_.pop_front();
}

void RegistrationService::SetReferenceTool(const std::string& name,
                                           const Eigen::Vector3d& tip_in_tool) {
  std::lock_guard lock(mutex_);
  reference_ = ReferenceFrame(name, tip_in_tool);
  AnchorInForce();
  tips_.clear();
  captures_.clear();
}

std::optional<std::string> RegistrationService::OnReferencePose(const core::PoseMessage& pose,
                                                                int64_t now_us) {
  std::lock_guard lock(mutex_);
  if (!reference_.defined() || pose.tool != reference_.tool()) return std::nullopt;
  reference_.Observe(pose, now_us);
  if (pose.visible) {
    // The pointer's poses of this instant, which came before it (tool order).
    for (auto it = tips_.rbegin(); it != tips_.rend() && it->capture_us == pose.t_us; ++it)
      it->in_reference = reference_.world_from_ref()->Inverse() * it->tip;
  }
  if (reference_.anchored_by_last_pose()) {
    current_.registration.ct_from_reference = reference_.ct_from_ref();
    spdlog::info(
        "registration: anchored to the reference '{}' at its first pose; it follows "
        "the phantom from now on",
        reference_.tool());
  }
  const nlohmann::json status = reference_.StatusJson(now_us);
  const std::string state = status["state"].get<std::string>();
  const core::RigidTransform live = reference_.LiveCtFromWorld();
  const int64_t since_us = now_us - last_reference_sent_us_;
  const bool moved = (live.translation - last_reference_sent_.translation).norm() > 0.05 ||
                     core::RotationAngleDeg(live.rotation, last_reference_sent_.rotation) > 0.02;
  // Browsers redraw the tools with it: often enough to follow a bump, not
  // at the full pose rate of a phantom at rest.
  if (state == last_reference_state_ && !(moved && since_us >= 100'000) && since_us < 1'000'000)
    return std::nullopt;
  last_reference_state_ = state;
  last_reference_sent_us_ = now_us;
  last_reference_sent_ = live;
  return status.dump();
}

core::RigidTransform RegistrationService::LiveCtFromWorld() const {
  std::lock_guard lock(mutex_);
  return reference_.LiveCtFromWorld();
}

core::RigidTransform RegistrationService::ViewsFromWorld() const {
  std::lock_guard lock(mutex_);
  return reference_.ViewsFromWorld();
}

nlohmann::json RegistrationService::ReferenceJson(int64_t now_us) const {
  std::lock_guard lock(mutex_);
  return reference_.StatusJson(now_us);
}

core::Result<Capture> RegistrationService::CaptureFiducial(int id, int64_t now_us) {
  std::lock_guard lock(mutex_);
  if (Find(id) == nullptr) {
    if (fiducials_.empty()) {
      return core::NotFound(
          "this CT has no fiducial list (start the server with --fiducials FILE)");
    }
    return core::NotFound("unknown fiducial " + std::to_string(id));
  }
  if (tips_.empty() || now_us - tips_.back().received_us > options_.max_pose_age_us) {
    return core::Conflict("the probe is not seen by the cameras: bring it into view on the bead");
  }
  auto c = MeanOfWindow(id);
  if (!c.ok()) return c.error();
  captures_[id] = *c;
  return c;
}

core::Result<Capture> RegistrationService::MeanOfWindow(int id) const {
  const int64_t from = tips_.back().received_us - options_.capture_window_us;
  std::vector<const TipSample*> window;
  for (const auto& s : tips_) {
    if (s.received_us >= from) window.push_back(&s);
  }
  int n = static_cast<int>(window.size());
  if (n < options_.min_capture_samples) {
    return core::Conflict("the probe was seen in only " + std::to_string(n) +
                          " poses of the last capture window: hold it in view on the bead");
  }
  const bool relative = reference_.defined();
  // The newest tip may still wait for its instant's reference pose (a capture
  // request between the two): leave it out rather than refuse.
  if (relative && !window.back()->in_reference && n > options_.min_capture_samples) {
    window.pop_back();
    --n;
  }
  for (const TipSample* s : window) {
    if (relative && !s->in_reference) {
      return core::Conflict("the reference tool '" + reference_.tool() +
                            "' is not seen: fiducials are taken relative to it, keep it in view");
    }
  }
  // With a reference, the mean and the stillness check are in its frame: a
  // tip resting on the bead of a moving phantom is still.
  const auto point = [relative](const TipSample* s) {
    return relative ? *s->in_reference : s->tip;
  };
  Capture c;
  c.id = id;
  c.samples = n;
  Eigen::Vector3d world = Eigen::Vector3d::Zero(), mean = Eigen::Vector3d::Zero();
  for (const TipSample* s : window) {
    world += s->tip;
    mean += point(s);
  }
  c.world = world / n;
  mean /= n;
  if (relative) c.in_reference = mean;
  double sq = 0;
  for (const TipSample* s : window) sq += (point(s) - mean).squaredNorm();
  c.spread_mm = std::sqrt(sq / n);
  if (c.spread_mm > options_.max_spread_mm) {
    char text[160];
    std::snprintf(text, sizeof text,
                  "the probe moved during the capture (tip spread %.1f mm > %.1f mm): hold it "
                  "still on the bead",
                  c.spread_mm, options_.max_spread_mm);
    return core::Conflict(text);
  }
  return c;
}

std::vector<Fiducial> RegistrationService::fiducials() const {
  std::lock_guard lock(mutex_);
  return fiducials_;
}

void RegistrationService::ReplaceFiducials(std::vector<Fiducial> fiducials) {
  std::lock_guard lock(mutex_);
  fiducials_ = std::move(fiducials);
  captures_.clear();
}

void RegistrationService::ClearCaptures() {
  std::lock_guard lock(mutex_);
  captures_.clear();
}

core::Result<RegistrationState> RegistrationService::Solve() {
  // OnChange runs outside mutex_ (it renders views, writes a file) but
  // inside this one: a second solve cannot overtake it.
  std::lock_guard solving(solve_mutex_);
  RegistrationState solved;
  {
    std::lock_guard lock(mutex_);
    auto registration = SolveCaptures();
    if (!registration.ok()) return registration.error();
    solved.source = RegistrationSource::kSolved;
    solved.registration = std::move(registration).value();
    current_ = solved;
    reference_.Anchor(solved.registration.ct_from_reference, solved.registration.ct_from_world);
  }
  if (on_change_) on_change_(solved);
  return solved;
}

core::Result<core::Registration> RegistrationService::SolveCaptures() const {
  if (captures_.size() < 3) {
    return Fail("capture at least 3 fiducials first (" + std::to_string(captures_.size()) +
                " captured)");
  }
  const bool relative = reference_.defined();
  std::vector<core::PairedPoint> pairs;
  // With a reference every capture has in_reference (MeanOfWindow), and
  // SetReferenceTool forgets older captures.
  for (const auto& [id, c] : captures_)
    pairs.push_back({id, Find(id)->ct, relative ? *c.in_reference : c.world});
  auto registration = core::RegisterPairedPoints(pairs);
  if (!registration.ok() || !relative) return registration;
  // Solved in the reference's frame: ct_from_world above is ct_from_ref.
  // The placement in force is the one at the last reference pose (every
  // capture had one), with the points in that world.
  const core::RigidTransform world_from_ref = *reference_.world_from_ref();
  registration->ct_from_reference = registration->ct_from_world;
  registration->ct_from_world = registration->ct_from_world * world_from_ref.Inverse();
  for (auto& p : registration->points) p.world = world_from_ref * p.world;
  return registration;
}

RegistrationState RegistrationService::current() const {
  std::lock_guard lock(mutex_);
  return current_;
}

nlohmann::json RegistrationService::StatusJson() const {
  std::lock_guard lock(mutex_);
  nlohmann::json list = nlohmann::json::array();
  for (const auto& f : fiducials_) {
    nlohmann::json item{{"id", f.id}, {"ct", core::ToJson(f.ct)}, {"world", nullptr}};
    if (auto it = captures_.find(f.id); it != captures_.end()) {
      item["world"] = core::ToJson(it->second.world);
      item["spread_mm"] = it->second.spread_mm;
    }
    list.push_back(std::move(item));
  }
  nlohmann::json out = StateJson(current_);
  out["fiducials"] = std::move(list);
  out["reference"] = nullptr;
  if (reference_.defined()) out["reference"] = reference_.StatusJson(core::SteadyNowUs());
  return out;
}

namespace {

// `explicit_path`, else `name` in the CT's folder or the folder above; "" if none.
fs::path FindBesideCt(const std::string& explicit_path, const std::string& ct_path,
                      const std::string& name) {
  if (!explicit_path.empty() || ct_path.empty()) return explicit_path;
  const fs::path ct(ct_path);
  const fs::path folder = fs::is_directory(ct) ? ct : ct.parent_path();
  for (const fs::path& candidate : {folder / name, folder.parent_path() / name}) {
    std::error_code ec;
    if (fs::is_regular_file(candidate, ec)) return candidate;
  }
  return {};
}

}  // namespace

core::Result<CtTargetList> FindTargets(const std::string& explicit_path,
                                       const std::string& ct_path) {
  const fs::path path = FindBesideCt(explicit_path, ct_path, "targets.json");
  CtTargetList list;
  if (path.empty()) return list;
  auto text = core::ReadTextFile(path, size_t{1} << 20);
  if (!text.ok()) return text.error();
  if (IsMarkupsFileName(path.string())) {
    // Slicer markups: each control point is a target named by its label.
    auto points = ParseMarkupsFile(*text, path.string());
    if (!points.ok()) return points.error();
    for (const auto& p : *points) {
      list.targets.push_back({p.label.empty() ? "target" : p.label.substr(0, 128), p.lps});
    }
    list.source = path.string();
    return list;
  }
  const auto json = nlohmann::json::parse(*text, nullptr, /*allow_exceptions=*/false);
  const std::string where = path.string() + ": ";
  if (!json.is_object() || !json.contains("targets") || !json["targets"].is_array()) {
    return Fail(where + "expected {\"targets\":[{\"name\":...,\"ct\":[x,y,z]}]}");
  }
  for (size_t i = 0; i < json["targets"].size(); ++i) {
    const auto& t = json["targets"][i];
    const std::string at = where + "targets[" + std::to_string(i) + "]";
    if (!t.is_object() || !t.contains("name") || !t["name"].is_string() ||
        t["name"].get<std::string>().empty() || t["name"].get<std::string>().size() > 128) {
      return Fail(at + ".name: expected a name of 1 to 128 characters");
    }
    if (!t.contains("ct") || !t["ct"].is_array() || t["ct"].size() != 3) {
      return Fail(at + ".ct: expected [x, y, z] (CT patient mm)");
    }
    CtTarget target{t["name"].get<std::string>(), Eigen::Vector3d::Zero()};
    for (int k = 0; k < 3; ++k) {
      const auto& v = t["ct"][static_cast<size_t>(k)];
      if (!v.is_number() || !std::isfinite(v.get<double>())) {
        return Fail(at + ".ct: expected three finite numbers");
      }
      target.ct[k] = v.get<double>();
    }
    list.targets.push_back(std::move(target));
  }
  list.source = path.string();
  return list;
}

core::Result<FiducialList> FindFiducials(const std::string& explicit_path,
                                         const std::string& ct_path) {
  const fs::path path = FindBesideCt(explicit_path, ct_path, "fiducials.json");
  FiducialList list;
  if (path.empty()) return list;
  if (IsMarkupsFileName(path.string())) {
    // Slicer markups: ids from the labels (FiducialIds).
    auto text = core::ReadTextFile(path, size_t{1} << 20);
    if (!text.ok()) return text.error();
    auto points = ParseMarkupsFile(*text, path.string());
    if (!points.ok()) return points.error();
    auto ids = FiducialIds(*points, path.string());
    if (!ids.ok()) return ids.error();
    for (size_t i = 0; i < points->size(); ++i)
      list.fiducials.push_back({(*ids)[i], (*points)[i].lps});
    list.source = path.string();
    return list;
  }
  auto points = core::LoadPointSet(path);
  if (!points.ok()) return points.error();
  if (points->points.empty()) return Fail(path.string() + ": no fiducials in \"points\"");
  for (const auto& [id, xyz] : points->points) list.fiducials.push_back({id, xyz});
  list.source = path.string();
  return list;
}

std::string RegistrationJson(const RegistrationState& state) { return StateJson(state).dump(); }

core::Status SaveSolvedRegistration(const std::string& path, const core::Registration& registration,
                                    const std::string& ct_source) {
  nlohmann::json out = core::RegistrationToJson(registration);
  out["ct"] = ct_source;
  return core::WriteFileAtomic(path, out.dump(2) + "\n");
}

core::Result<std::optional<core::Registration>> LoadSolvedRegistration(
    const std::string& path, const std::string& ct_source) {
  std::error_code ec;
  if (!fs::exists(path, ec)) return std::optional<core::Registration>();
  auto text = core::ReadTextFile(path);
  if (!text.ok()) return text.error();
  auto json = nlohmann::json::parse(*text, nullptr, /*allow_exceptions=*/false);
  if (!json.is_object() || !json.contains("ct") || !json["ct"].is_string()) {
    return Fail(path + ": not a saved registration (no \"ct\")");
  }
  if (json["ct"].get<std::string>() != ct_source) return std::optional<core::Registration>();
  auto registration = core::ParseRegistration(*text, path);
  if (!registration.ok()) return registration.error();
  return std::optional<core::Registration>(std::move(registration).value());
}

}  // namespace station::server::registration
