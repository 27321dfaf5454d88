// Live CT-to-world registration (spec section 3): the CT's fiducial list, the
// probe tip captured on each fiducial, the paired-point solve, and the
// registration in force, which the C-arm views and new sessions follow.
#pragma once

#include <Eigen/Core>
#include <deque>
#include <functional>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "core/files.h"
#include "core/protocol.h"
#include "core/result.h"
#include "server/registration/reference_frame.h"

namespace station::server::registration {

struct Fiducial {
  int id = 0;
  Eigen::Vector3d ct;  // CT patient coordinates (LPS mm)
};

// Where the registration in force came from.
enum class RegistrationSource { kDefault, kFile, kSolved };

struct RegistrationState {
  core::Registration registration;
  RegistrationSource source = RegistrationSource::kDefault;
};

struct Capture {
  int id = 0;
  Eigen::Vector3d world;  // mean tip over the capture window
  // With a reference tool: the mean tip in the reference's frame (each tip
  // taken through the reference pose of its instant), which the solve uses,
  // so the phantom may move between captures.
  std::optional<Eigen::Vector3d> in_reference;
  double spread_mm = 0;  // RMS distance of the window's tips from it
  int samples = 0;
};

struct RegistrationServiceOptions {
  int64_t capture_window_us = 300'000;  // tips averaged for one capture
  int min_capture_samples = 3;          // visible poses in that window
  double max_spread_mm = 1.5;           // the probe must rest on the bead
  int64_t max_pose_age_us = 500'000;    // newest visible pose older: not seen
};

// Thread-safe: poses arrive on the tracking thread, requests on workers.
class RegistrationService {
 public:
  // Called (outside the lock) with each newly solved registration.
  using OnChange = std::function<void(const RegistrationState&)>;

  RegistrationService(std::vector<Fiducial> fiducials, RegistrationState initial,
                      OnChange on_change, RegistrationServiceOptions options = {});

  // A live pose of the pointer (the tool digitising fiducials); `now_us` on
  // the steady clock (core::SteadyNowUs).
  void OnPose(const core::PoseMessage& pose, int64_t now_us);

  // The tool set's reference tool (ToolDefinition::is_reference): from now
  // on captures are taken relative to it and a solve anchors the CT to it.
  // Call before poses flow; without it the registration stays in the world.
  void SetReferenceTool(const std::string& name, const Eigen::Vector3d& tip_in_tool);
  // A live pose of the reference tool. Returns the /ws/live "reference"
  // message when one is due: the state changed, or the transform moved
  // (at most every 100 ms), or 1 s passed.
  std::optional<std::string> OnReferencePose(const core::PoseMessage& pose, int64_t now_us);
  // The CT-to-world transform that follows the reference (the registration
  // in force when there is none or it is not anchored).
  core::RigidTransform LiveCtFromWorld() const;
  // ReferenceFrame::ViewsFromWorld: identity without a reference tool.
  core::RigidTransform ViewsFromWorld() const;
  // ReferenceFrame::StatusJson.
  nlohmann::json ReferenceJson(int64_t now_us) const;

  // Takes the probe tip, averaged over the last capture window, as fiducial
  // `id`'s world position. Errors: unknown id (kNotFound); probe not seen or
  // moving (kConflict).
  core::Result<Capture> CaptureFiducial(int id, int64_t now_us);
  void ClearCaptures();
  // Paired-point registration of the captured fiducials (>= 3, not in a
  // line); on success it is in force and OnChange has been called. With a
  // reference tool the pairs are CT to reference, the result carries
  // ct_from_reference and its ct_from_world is the placement at the last
  // reference pose. Solves
  // run one at a time, OnChange included, so the views and the state in
  // force always end on the same solve.
  core::Result<RegistrationState> Solve();

  RegistrationState current() const;
  // The CT's fiducial list.
  std::vector<Fiducial> fiducials() const;
  // Puts another fiducial list in force (an upload from Slicer) and forgets
  // the captures, which belonged to the old list. The registration in force
  // stays until the next solve.
  void ReplaceFiducials(std::vector<Fiducial> fiducials);
  // {"fiducials":[{"id","ct","world"|null,"spread_mm"}],"source",
  //  "ct_from_world","fre_mm"|null,"points","reference":{...}|null}
  nlohmann::json StatusJson() const;

  static const char* SourceName(RegistrationSource source);

 private:
  struct TipSample {
    int64_t received_us;
    int64_t capture_us;  // the instant's capture time (PoseMessage::t_us)
    Eigen::Vector3d tip;
    std::optional<Eigen::Vector3d> in_reference;  // with the reference seen
  };
  const Fiducial* Find(int id) const;  // with mutex_ held
  // Anchors the reference to the registration in force: its ct_from_reference,
  // or at the reference's next pose for a measured one without (mutex_ held).
  void AnchorInForce();
  // The capture of `id` from the window's samples (mutex_ held).
  core::Result<Capture> MeanOfWindow(int id) const;
  // The solve's registration from the captures (mutex_ held).
  core::Result<core::Registration> SolveCaptures() const;

  std::vector<Fiducial> fiducials_;  // under mutex_
  const OnChange on_change_;
  const RegistrationServiceOptions options_;
  std::mutex solve_mutex_;  // held over a whole Solve, OnChange included
  mutable std::mutex mutex_;
  std::deque<TipSample> tips_;  // visible poses of the last second
  std::map<int, Capture> captures_;
  RegistrationState current_;
  ReferenceFrame reference_;
  std::string last_reference_state_;
  int64_t last_reference_sent_us_ = 0;
  core::RigidTransform last_reference_sent_;
};

// The fiducial list of a CT: `explicit_path` when given, else a
// fiducials.json in the CT's folder or the folder above (what `station-ct
// phantom` writes beside its dicom/ folder). A .mrk.json or .fcsv path is
// read as Slicer markups (slicer_files.h: LPS or RAS, ids from the labels).
// Frame format:
// {"points":[{"id":1,"xyz":[x,y,z]}]} in CT patient coordinates. nullopt
// Finding none is not an error (an empty list).
struct FiducialList {
  std::vector<Fiducial> fiducials;
  std::string source;  // the file read; "" if none
};
core::Result<FiducialList> FindFiducials(const std::string& explicit_path,
                                         const std::string& ct_path);

// Named anatomical targets of a CT (session metric: the tip's closest
// approach): `explicit_path`, else targets.json beside the CT as for the
// fiducials. Format {"targets":[{"name":"...","ct":[x,y,z]}]}, CT patient mm,
// or Slicer markups (.mrk.json, .fcsv: one target per control point, named
// by its label).
struct CtTarget {
  std::string name;
  Eigen::Vector3d ct;
};
struct CtTargetList {
  std::vector<CtTarget> targets;
  std::string source;  // the file read; "" if none
};
core::Result<CtTargetList> FindTargets(const std::string& explicit_path,
                                       const std::string& ct_path);

// registration.json content of a state, with our extension "source"
// ("default", "file", "solved"); the default placement has "fre_mm": null.
std::string RegistrationJson(const RegistrationState& state);

// The last solved registration kept in the data folder, so that a restart
// keeps it: registration.json plus "ct", the CT it belongs to. Written
// atomically.
core::Status SaveSolvedRegistration(const std::string& path, const core::Registration& registration,
                                    const std::string& ct_source);
// The saved registration if `path` exists and belongs to `ct_source`;
// nullopt otherwise (none, another CT). An unreadable file is an error.
core::Result<std::optional<core::Registration>> LoadSolvedRegistration(
    const std::string& path, const std::string& ct_source);

}  // namespace station::server::registration
