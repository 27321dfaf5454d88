// World frame from a recording: cross-camera matching, triangulation,
// labelling by inter-point distances, still averaging, alignment.
#include "calib/frame_labelling.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>
#include <set>

#include "calib/capture_pairing.h"
#include "calib/frame_alignment.h"
#include "core/rigid_fit.h"
#include "core/triangulation.h"

namespace station::calib {
namespace {

using core::Fail;
using core::Result;

void Progress(const FrameCaptureOptions& o, const std::string& line) {
  if (o.progress) o.progress(line);
}

std::string Mm(double v) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.3g", v);
  return buf;
}

double Median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

}  // namespace

// ---- ground plane ----

core::Status GroundPlane::Validate() const {
  if (origin_id == x_id || origin_id == y_id || x_id == y_id)
    return Fail("ground plane: the three marker ids must differ");
  if (!(x_arm_mm > 0) || !(y_arm_mm > 0)) return Fail("ground plane: arm lengths must be > 0 mm");
  if (!std::isfinite(marker_height_mm)) return Fail("ground plane: marker_height_mm is not finite");
  return core::OkStatus();
}

core::PointSet GroundPlane::Frame() const {
  core::PointSet s;
  s.points[origin_id] = Eigen::Vector3d(0, 0, marker_height_mm);
  s.points[x_id] = Eigen::Vector3d(x_arm_mm, 0, marker_height_mm);
  s.points[y_id] = Eigen::Vector3d(0, y_arm_mm, marker_height_mm);
  return s;
}

Result<GroundPlane> ParseGroundPlane(std::string_view text, const std::string& source) {
  const nlohmann::json j = nlohmann::json::parse(text, nullptr, false);
  if (j.is_discarded() || !j.is_object()) return Fail(source + ": not a JSON object");
  GroundPlane g;
  auto number = [&](const char* key, double* out, bool required) -> core::Status {
    if (!j.contains(key)) {
      if (required) return Fail(source + ": " + key + ": missing");
      return core::OkStatus();
    }
    if (!j[key].is_number()) return Fail(source + ": " + key + ": must be a number");
    *out = j[key].get<double>();
    return core::OkStatus();
  };
  auto id = [&](const char* key, int* out) -> core::Status {
    if (!j.contains(key)) return core::OkStatus();
    if (!j[key].is_number_integer()) return Fail(source + ": " + key + ": must be an integer");
    *out = j[key].get<int>();
    return core::OkStatus();
  };
  STATION_RETURN_IF_ERROR(number("x_arm_mm", &g.x_arm_mm, true));
  STATION_RETURN_IF_ERROR(number("y_arm_mm", &g.y_arm_mm, true));
  STATION_RETURN_IF_ERROR(number("marker_height_mm", &g.marker_height_mm, false));
  STATION_RETURN_IF_ERROR(id("origin_id", &g.origin_id));
  STATION_RETURN_IF_ERROR(id("x_id", &g.x_id));
  STATION_RETURN_IF_ERROR(id("y_id", &g.y_id));
  auto valid = g.Validate();
  if (!valid.ok()) return Fail(source + ": " + valid.error().message);
  return g;
}

core::Result<FrameAlignmentMethod> ParseFrameAlignmentMethod(std::string_view name) {
  if (name == "rigid") return FrameAlignmentMethod::kRigidLeastSquares;
  if (name == "ml") return FrameAlignmentMethod::kMaximumLikelihood;
  return Fail("frame alignment: expected rigid or ml, got '" + std::string(name) + "'");
}

core::Status FrameCaptureOptions::Validate() const {
  if (min_stills < 1) return Fail("min_stills must be >= 1");
  if (!(max_match_error_px > 0)) return Fail("max_match_error_px must be > 0");
  if (!(distance_tolerance_mm > 0)) return Fail("distance_tolerance_mm must be > 0");
  if (!(max_motion_mm > 0)) return Fail("max_motion_mm must be > 0");
  if (pair_tolerance_us < 0) return Fail("pair_tolerance_us must be >= 0");
  if (!(huber_px > 0)) return Fail("huber_px must be > 0");
  if (max_iterations < 1) return Fail("max_iterations must be >= 1");
  return core::OkStatus();
}

// ---- labelling ----
namespace {

using Assignment = std::vector<std::pair<int, size_t>>;  // (frame id, point), by id

struct Labeller {
  const std::vector<Eigen::Vector3d>& points;
  std::vector<int> ids;
  std::vector<Eigen::Vector3d> frame_xyz;
  double tol;

  // Each frame point the nearest point (aligned by `frame_from_points`)
  // within `radius`, one to one (the nearer claim wins).
  Assignment Assign(const core::RigidTransform& frame_from_points, double radius) const {
    std::vector<std::pair<double, std::pair<size_t, size_t>>> claims;  // (d, (frame i, point))
    for (size_t p = 0; p < points.size(); ++p) {
      const Eigen::Vector3d x = frame_from_points * points[p];
      for (size_t i = 0; i < frame_xyz.size(); ++i) {
        const double d = (x - frame_xyz[i]).norm();
        if (d <= radius) claims.push_back({d, {i, p}});
      }
    }
    std::sort(claims.begin(), claims.end());
    std::vector<bool> frame_used(frame_xyz.size()), point_used(points.size());
    Assignment out;
    for (const auto& [d, ip] : claims) {
      if (frame_used[ip.first] || point_used[ip.second]) continue;
      frame_used[ip.first] = point_used[ip.second] = true;
      out.push_back({ids[ip.first], ip.second});
    }
    std::sort(out.begin(), out.end());
    return out;
  }

  // Rigid fit frame_from_points of an assignment and its RMS (mm).
  std::optional<std::pair<core::RigidTransform, double>> Fit(const Assignment& a) const {
    std::vector<Eigen::Vector3d> from, to;
    for (const auto& [id, p] : a) {
      from.push_back(points[p]);
      to.push_back(
          frame_xyz[static_cast<size_t>(std::find(ids.begin(), ids.end(), id) - ids.begin())]);
    }
    auto t = core::FitRigidTransform(from, to);
    if (!t.ok()) return std::nullopt;
    double sum2 = 0;
    for (size_t i = 0; i < from.size(); ++i) sum2 += (*t * from[i] - to[i]).squaredNorm();
    return std::make_pair(*t, std::sqrt(sum2 / static_cast<double>(from.size())));
  }

  // The labelling proposed by frame triangle (i, j, k) on points (a, b, c):
  // align, assign, refit on everything assigned and assign again.
  std::optional<std::pair<Assignment, core::RigidTransform>> Propose(
      const std::array<size_t, 3>& f, const std::array<size_t, 3>& p) const {
    const Assignment seed = {{ids[f[0]], p[0]}, {ids[f[1]], p[1]}, {ids[f[2]], p[2]}};
    auto fit = Fit(seed);
    if (!fit) return std::nullopt;
    Assignment a = Assign(fit->first, 2.0 * tol);
    for (int round = 0; round < 2 && a.size() >= 3; ++round) {
      fit = Fit(a);
      if (!fit) return std::nullopt;
      a = Assign(fit->first, tol);
    }
    if (a.size() < 3) return std::nullopt;
    fit = Fit(a);
    if (!fit || fit->second > tol) return std::nullopt;
    return std::make_pair(a, fit->first);
  }
};

double Distance(const Eigen::Vector3d& a, const Eigen::Vector3d& b) { return (a - b).norm(); }

// Frame triangles large enough to fix a rotation (not collinear within the
// tolerance).
std::vector<std::array<size_t, 3>> FrameTriangles(const std::vector<Eigen::Vector3d>& f,
                                                  double tol) {
  std::vector<std::array<size_t, 3>> out;
  for (size_t i = 0; i < f.size(); ++i) {
    for (size_t j = i + 1; j < f.size(); ++j) {
      for (size_t k = j + 1; k < f.size(); ++k) {
        const double twice_area = (f[j] - f[i]).cross(f[k] - f[i]).norm();
        const double longest =
            std::max({Distance(f[i], f[j]), Distance(f[i], f[k]), Distance(f[j], f[k])});
        // Height over the longest side: well above the tolerance.
        if (longest > 0 && twice_area / longest > 4.0 * tol) out.push_back({i, j, k});
      }
    }
  }
  return out;
}

bool Contains(const Assignment& a, int id, size_t point) {
  return std::binary_search(a.begin(), a.end(), std::make_pair(id, point));
}

std::string DescribeDifference(const Assignment& x, const Assignment& y) {
  for (const auto& [id, p] : x) {
    for (const auto& [id2, p2] : y) {
      if (id2 == id && p2 != p) {
        return "frame point " + std::to_string(id) + " is point " + std::to_string(p) +
               " in one and point " + std::to_string(p2) + " in the other";
      }
    }
  }
  return "they label different points";
}

// Whether two alignments (frame from points) put every frame point within
// `tol` of the same place among the points.
bool SamePlacement(const core::RigidTransform& a, const core::RigidTransform& b,
                   const std::vector<Eigen::Vector3d>& frame_xyz, double tol) {
  const core::RigidTransform a_points = a.Inverse(), b_points = b.Inverse();
  for (const auto& f : frame_xyz) {
    if ((a_points * f - b_points * f).norm() > tol) return false;
  }
  return true;
}

}  // namespace

Result<FrameLabelling> LabelFramePoints(const std::vector<Eigen::Vector3d>& points,
                                        const core::PointSet& frame, double tolerance_mm,
                                        int min_points,
                                        const std::optional<Eigen::Vector3d>& above) {
  Labeller L{points, {}, {}, tolerance_mm};
  for (const auto& [id, xyz] : frame.points) {
    L.ids.push_back(id);
    L.frame_xyz.push_back(xyz);
  }
  const auto triangles = FrameTriangles(L.frame_xyz, tolerance_mm);
  if (triangles.empty()) return Fail("the frame has no three points off a line");
  std::vector<std::pair<Assignment, core::RigidTransform>> found;
  const size_t n = points.size();
  auto near = [&](size_t a, size_t b, size_t i, size_t j) {
    return std::abs(Distance(points[a], points[b]) - Distance(L.frame_xyz[i], L.frame_xyz[j])) <=
           tolerance_mm;
  };
  for (const auto& t : triangles) {
    for (size_t a = 0; a < n; ++a) {
      for (size_t b = 0; b < n; ++b) {
        if (b == a || !near(a, b, t[0], t[1])) continue;
        for (size_t c = 0; c < n; ++c) {
          if (c == a || c == b || !near(a, c, t[0], t[2]) || !near(b, c, t[1], t[2])) continue;
          // A triangle inside a labelling already found proposes it again.
          bool known = false;
          for (const auto& [f, _] : found) {
            known = known || (Contains(f, L.ids[t[0]], a) && Contains(f, L.ids[t[1]], b) &&
                              Contains(f, L.ids[t[2]], c));
          }
          if (known) continue;
          auto proposal = L.Propose(t, {a, b, c});
          if (!proposal) continue;
          if (above && (proposal->second * *above).z() <= 0) continue;
          bool duplicate = false;
          for (const auto& [f, _] : found) duplicate = duplicate || f == proposal->first;
          if (!duplicate) found.push_back(std::move(*proposal));
        }
      }
    }
  }
  size_t best = 0;
  for (const auto& [f, _] : found) best = std::max(best, f.size());
  std::vector<const std::pair<Assignment, core::RigidTransform>*> winners;
  for (const auto& proposal : found) {
    if (proposal.first.size() == best) winners.push_back(&proposal);
  }
  if (static_cast<int>(best) < min_points) {
    return Fail("too few frame points labelled: " + std::to_string(best) + " of " +
                std::to_string(frame.points.size()) + " match the frame's distances within " +
                Mm(tolerance_mm) + " mm, " + std::to_string(min_points) + " needed" +
                (above ? " (with the cameras on the frame's +z side)" : ""));
  }
  // Winners that place the frame alike differ only in which of two close
  // blobs (a split or doubled marker) is one frame point: the best fit is
  // the labelling. Winners that place it apart are a symmetric frame.
  const Assignment* chosen = &winners[0]->first;
  double chosen_rms = L.Fit(*chosen)->second;
  for (size_t w = 1; w < winners.size(); ++w) {
    if (!SamePlacement(winners[0]->second, winners[w]->second, L.frame_xyz, tolerance_mm)) {
      return Fail("labelling is ambiguous: " + std::to_string(winners.size()) +
                  " labellings match " + std::to_string(best) + " points within " +
                  Mm(tolerance_mm) + " mm (" +
                  DescribeDifference(winners[0]->first, winners[w]->first) +
                  "); the frame is symmetric or the distance tolerance too wide");
    }
    const double rms = L.Fit(winners[w]->first)->second;
    if (rms < chosen_rms) chosen = &winners[w]->first, chosen_rms = rms;
  }
  FrameLabelling out;
  for (const auto& [id, p] : *chosen) out.point_of_id[id] = p;
  for (int id : L.ids) {
    if (!out.point_of_id.count(id)) out.missing_ids.push_back(id);
  }
  out.extra_points = static_cast<int>(n - best);
  out.rms_mm = chosen_rms;
  return out;
}

// ---- matching and triangulation ----
namespace {

// One blob of one camera at one instant.
struct Blob {
  size_t camera = 0;
  int id = 0;  // the marker's colour: only blobs of one id match
  Eigen::Vector2d raw;
  Eigen::Vector2d ideal;
  bool used = false;
};

// A triangulated point and the blobs it came from.
struct TrackedPoint {
  Eigen::Vector3d xyz;
  std::vector<size_t> blobs;  // indices into the instant's blobs
};

struct Instant {
  int64_t t_us = 0;
  std::vector<Blob> blobs;
  std::vector<TrackedPoint> points;
};

// A two-view match candidate: blobs a (camera i) and b (camera j).
struct Candidate {
  double error_px;
  size_t a, b;
};

std::optional<core::Triangulated> TriangulateBlobs(const std::vector<Blob>& blobs,
                                                   const std::vector<size_t>& use,
                                                   const core::Calibration& cal,
                                                   const std::vector<size_t>& cam_index) {
  std::vector<core::ViewObservation> views;
  for (size_t b : use) {
    views.push_back({cal.cameras[cam_index[blobs[b].camera]].ideal_projection(), blobs[b].ideal});
  }
  return core::Triangulate(views);
}

double MaxResidual(const core::Triangulated& t) {
  return *std::max_element(t.residuals_px.begin(), t.residuals_px.end());
}

// Matches the instant's blobs across cameras (see MatchInstant).
class Matcher {
 public:
  Matcher(Instant& instant, const core::Calibration& cal, const std::vector<size_t>& cam_index,
          size_t cameras, double max_px)
      : in_(instant), cal_(cal), cam_index_(cam_index), cameras_(cameras), max_px_(max_px) {}

  // Greedy by match error: a match is extended to the other cameras and
  // accepted when consistent. A two-view match that is not the sole
  // candidate of both its blobs may be a ghost (two markers on one epipolar
  // line, common with two cameras and a frame in rows): such matches are
  // kept as tentative points, their blobs left free, and the labelling,
  // which tolerates extra points, picks the true ones.
  void Run() {
    std::vector<Candidate> candidates = Candidates();
    std::sort(candidates.begin(), candidates.end(),
              [](const Candidate& x, const Candidate& y) { return x.error_px < y.error_px; });
    std::vector<std::vector<size_t>> tentative;
    for (const Candidate& c : candidates) {
      if (in_.blobs[c.a].used || in_.blobs[c.b].used) continue;
      std::vector<size_t> track = {c.a, c.b};
      Extend(&track);
      if (track.size() == 2 &&
          (Count(c.a, in_.blobs[c.b].camera) > 1 || Count(c.b, in_.blobs[c.a].camera) > 1)) {
        tentative.push_back(track);
        continue;
      }
      if (Accept(track)) {
        for (size_t b : track) in_.blobs[b].used = true;
      }
    }
    for (const auto& track : tentative) {
      if (!in_.blobs[track[0]].used && !in_.blobs[track[1]].used) Accept(track);
    }
  }

 private:
  bool Accept(const std::vector<size_t>& track) {
    auto tri = TriangulateBlobs(in_.blobs, track, cal_, cam_index_);
    if (!tri || MaxResidual(*tri) > max_px_) return false;
    in_.points.push_back({tri->point_in_world, track});
    return true;
  }

  std::vector<Candidate> Candidates() {
    std::vector<Candidate> out;
    for (size_t a = 0; a < in_.blobs.size(); ++a) {
      for (size_t b = a + 1; b < in_.blobs.size(); ++b) {
        if (in_.blobs[a].camera == in_.blobs[b].camera || in_.blobs[a].id != in_.blobs[b].id)
          continue;
        auto tri = TriangulateBlobs(in_.blobs, {a, b}, cal_, cam_index_);
        if (!tri || MaxResidual(*tri) > max_px_) continue;
        out.push_back({MaxResidual(*tri), a, b});
        partners_[{a, in_.blobs[b].camera}].push_back(b);
        partners_[{b, in_.blobs[a].camera}].push_back(a);
      }
    }
    return out;
  }

  // Unused blobs of `camera` that `blob` could match.
  int Count(size_t blob, size_t camera) const {
    auto it = partners_.find({blob, camera});
    if (it == partners_.end()) return 0;
    int n = 0;
    for (size_t b : it->second) n += !in_.blobs[b].used;
    return n;
  }

  // Adds, camera by camera, the unused blob nearest to the track's
  // reprojection when the track stays consistent with it.
  void Extend(std::vector<size_t>* track) {
    for (size_t cam = 0; cam < cameras_; ++cam) {
      bool has = false;
      for (size_t b : *track) has = has || in_.blobs[b].camera == cam;
      if (has) continue;
      auto tri = TriangulateBlobs(in_.blobs, *track, cal_, cam_index_);
      if (!tri) return;
      auto px = core::ProjectWithMatrix(cal_.cameras[cam_index_[cam]].ideal_projection(),
                                        tri->point_in_world);
      if (!px) continue;
      size_t best = in_.blobs.size();
      double best_d = max_px_;
      for (size_t b = 0; b < in_.blobs.size(); ++b) {
        const Blob& blob = in_.blobs[b];
        if (blob.camera != cam || blob.used || blob.id != in_.blobs[track->front()].id) continue;
        const double d = (blob.ideal - *px).norm();
        if (d <= best_d) {
          best_d = d;
          best = b;
        }
      }
      if (best == in_.blobs.size()) continue;
      track->push_back(best);
      auto with = TriangulateBlobs(in_.blobs, *track, cal_, cam_index_);
      if (!with || MaxResidual(*with) > max_px_) track->pop_back();
    }
  }

  Instant& in_;
  const core::Calibration& cal_;
  const std::vector<size_t>& cam_index_;
  size_t cameras_;
  double max_px_;
  // (blob, other camera) -> the blobs of that camera it could match.
  std::map<std::pair<size_t, size_t>, std::vector<size_t>> partners_;
};

}  // namespace

// ---- the recording ----
namespace {

struct Recording {
  std::vector<size_t> cam_index;  // recording camera -> calibration camera
  std::vector<std::string> names;
  std::vector<Instant> instants;
};

// The recording's frames by camera, each in capture order; every camera in
// the calibration with a lens model, at least two cameras.
Result<std::map<std::string, std::vector<const core::FrameMessage*>>> GroupFrames(
    const std::vector<core::FrameMessage>& frames, const core::Calibration& calibration) {
  for (const auto& cam : calibration.cameras) {
    if (!cam.has_model()) {
      return Fail("camera '" + cam.name() +
                  "' has no lens model (a DLT P); the world frame from a recording needs "
                  "wand-solved cameras");
    }
  }
  std::map<std::string, std::vector<const core::FrameMessage*>> by_camera;
  for (const auto& f : frames) {
    const core::Camera* cam = calibration.Find(f.camera);
    if (!cam) {
      return Fail("the recording has frames of camera '" + f.camera +
                  "', which is not in the calibration");
    }
    by_camera[f.camera].push_back(&f);
  }
  if (by_camera.size() < 2) {
    return Fail("the recording has frames of " + std::to_string(by_camera.size()) + " camera(s)" +
                (by_camera.empty() ? "" : " ('" + by_camera.begin()->first + "')") +
                "; the frame's points must be seen by at least 2 cameras");
  }
  for (auto& [name, v] : by_camera) {
    std::sort(v.begin(), v.end(), [](const core::FrameMessage* x, const core::FrameMessage* y) {
      return x->t_us < y->t_us;
    });
  }
  return by_camera;
}

size_t CalibrationIndex(const core::Calibration& cal, const std::string& name) {
  for (size_t i = 0; i < cal.cameras.size(); ++i) {
    if (cal.cameras[i].name() == name) return i;
  }
  return cal.cameras.size();
}

// Pairs the frames into capture instants against the camera with the most
// frames, and matches and triangulates each instant's blobs.
Result<Recording> TriangulateRecording(const std::vector<core::FrameMessage>& frames,
                                       const core::Calibration& cal,
                                       const FrameCaptureOptions& options) {
  auto grouped = GroupFrames(frames, cal);
  if (!grouped.ok()) return grouped.error();
  Recording rec;
  size_t ref = 0;
  std::vector<const std::vector<const core::FrameMessage*>*> per_camera;
  for (const auto& [name, v] : *grouped) {
    if (!per_camera.empty() && v.size() > per_camera[ref]->size()) ref = per_camera.size();
    rec.names.push_back(name);
    rec.cam_index.push_back(CalibrationIndex(cal, name));
    per_camera.push_back(&v);
  }
  int64_t tolerance = options.pair_tolerance_us;
  if (tolerance == 0) {
    std::vector<int64_t> t;
    for (const auto* f : *per_camera[ref]) t.push_back(f->t_us);
    tolerance = HalfMedianPeriodUs(t);
  }
  auto time_of = [](const core::FrameMessage* f) { return f->t_us; };
  for (const core::FrameMessage* rf : *per_camera[ref]) {
    Instant instant;
    instant.t_us = rf->t_us;
    for (size_t c = 0; c < per_camera.size(); ++c) {
      const core::FrameMessage* const* f =
          c == ref ? &rf : NearestInTime(*per_camera[c], rf->t_us, tolerance, time_of);
      if (!f) continue;
      const core::Camera& cam = cal.cameras[rec.cam_index[c]];
      for (const auto& m : (*f)->markers) {
        if (options.marker_id >= 0 && m.id != options.marker_id) continue;
        const Eigen::Vector2d raw(m.u, m.v);
        auto ideal = cam.Undistort(raw);
        if (ideal.ok()) instant.blobs.push_back({c, m.id, raw, *ideal, false});
      }
    }
    Matcher(instant, cal, rec.cam_index, per_camera.size(), options.max_match_error_px).Run();
    rec.instants.push_back(std::move(instant));
  }
  return rec;
}

std::vector<Eigen::Vector3d> PointsOf(const Instant& instant) {
  std::vector<Eigen::Vector3d> out;
  for (const auto& p : instant.points) out.push_back(p.xyz);
  return out;
}

// Labels every instant: the one with the most points by LabelFramePoints
// (its errors are the answer's), the others by transferring its labels to
// the nearest points, or, where that labels clearly fewer points (the frame
// moved), by LabelFramePoints of their own. Instants that cannot be labelled get an
// empty labelling.
Result<std::vector<std::map<int, size_t>>> LabelInstants(
    const Recording& rec, const core::PointSet& frame, const FrameCaptureOptions& options,
    int min_points, const std::optional<Eigen::Vector3d>& above) {
  size_t ref = 0;
  for (size_t i = 0; i < rec.instants.size(); ++i) {
    if (rec.instants[i].points.size() > rec.instants[ref].points.size()) ref = i;
  }
  if (rec.instants.empty() || rec.instants[ref].points.empty())
    return Fail("no blob of the recording is seen by 2 cameras consistently (within " +
                Mm(options.max_match_error_px) + " px); is the calibration the rig's?");
  auto reference = LabelFramePoints(PointsOf(rec.instants[ref]), frame,
                                    options.distance_tolerance_mm, min_points, above);
  if (!reference.ok()) return reference.error();
  std::map<int, Eigen::Vector3d> ref_xyz;
  for (const auto& [id, p] : reference->point_of_id) ref_xyz[id] = rec.instants[ref].points[p].xyz;
  std::vector<std::map<int, size_t>> out(rec.instants.size());
  for (size_t i = 0; i < rec.instants.size(); ++i) {
    const Instant& in = rec.instants[i];
    std::set<size_t> taken;
    for (const auto& [id, xyz] : ref_xyz) {
      size_t best = in.points.size();
      // Generous: a tight radius would keep only the points whose noise
      // agrees with the reference instant's and bias the averages to it.
      double best_d = 3.0 * options.distance_tolerance_mm;
      for (size_t p = 0; p < in.points.size(); ++p) {
        const double d = (in.points[p].xyz - xyz).norm();
        if (d <= best_d && !taken.count(p)) {
          best_d = d;
          best = p;
        }
      }
      if (best == in.points.size()) continue;
      taken.insert(best);
      out[i][id] = best;
    }
    // Most of the reference's labels transferred: the frame is where it
    // was (a label or two lost to noise or a ghost costs no relabelling).
    if (static_cast<int>(out[i].size()) >=
        std::max<int>(min_points, static_cast<int>(ref_xyz.size()) - 2))
      continue;
    auto own =
        LabelFramePoints(PointsOf(in), frame, options.distance_tolerance_mm, min_points, above);
    if (own.ok() && own->point_of_id.size() >= out[i].size()) out[i] = own->point_of_id;
    if (static_cast<int>(out[i].size()) < min_points) out[i].clear();
  }
  return out;
}

}  // namespace

// ---- stills, averaging and alignment ----
namespace {

// Per frame id the median position over the labelled instants; an instant
// is still when the rigid motion from those medians to its labelled points
// moves none of them more than max_motion_mm.
std::vector<size_t> StillInstants(const Recording& rec,
                                  const std::vector<std::map<int, size_t>>& labels,
                                  const FrameCaptureOptions& options) {
  std::map<int, std::array<std::vector<double>, 3>> coords;
  for (size_t i = 0; i < labels.size(); ++i) {
    for (const auto& [id, p] : labels[i]) {
      for (int k = 0; k < 3; ++k) coords[id][k].push_back(rec.instants[i].points[p].xyz[k]);
    }
  }
  std::map<int, Eigen::Vector3d> median;
  for (const auto& [id, c] : coords) median[id] = {Median(c[0]), Median(c[1]), Median(c[2])};
  std::vector<size_t> still;
  for (size_t i = 0; i < labels.size(); ++i) {
    if (labels[i].empty()) continue;
    std::vector<Eigen::Vector3d> from, to;
    for (const auto& [id, p] : labels[i]) {
      from.push_back(median[id]);
      to.push_back(rec.instants[i].points[p].xyz);
    }
    // The frame's motion from its median pose: the rigid fit averages the
    // triangulation noise of the points (one point's noise alone, with two
    // cameras, often exceeds a millimetre in depth).
    auto motion = core::FitRigidTransform(from, to);
    if (!motion.ok()) continue;
    double worst = 0;
    for (const auto& m : from) worst = std::max(worst, (*motion * m - m).norm());
    if (worst <= options.max_motion_mm) still.push_back(i);
  }
  return still;
}

// What the still instants average to.
struct Averages {
  std::map<int, Eigen::Vector3d> xyz;
  std::map<int, double> sd_mm;
  std::vector<core::PointObservations> pixels;  // per recording camera, mean raw pixels
  int extra_blobs = 0;
};

// Points that are no frame point: unlabelled, and sharing no blob with a
// labelled point (not a tentative ghost of one).
double ExtraPoints(const Instant& in, const std::map<int, size_t>& labels) {
  std::set<size_t> labelled_blobs, labelled_points;
  for (const auto& [id, p] : labels) {
    labelled_points.insert(p);
    labelled_blobs.insert(in.points[p].blobs.begin(), in.points[p].blobs.end());
  }
  std::set<size_t> extra_blobs;
  int extra = 0;
  for (size_t p = 0; p < in.points.size(); ++p) {
    if (labelled_points.count(p)) continue;
    bool shares = false;
    for (size_t b : in.points[p].blobs)
      shares = shares || labelled_blobs.count(b) || extra_blobs.count(b);
    if (shares) continue;
    extra_blobs.insert(in.points[p].blobs.begin(), in.points[p].blobs.end());
    ++extra;
  }
  return extra;
}

Averages Average(const Recording& rec, const std::vector<std::map<int, size_t>>& labels,
                 const std::vector<size_t>& still, const core::Calibration& cal) {
  std::map<int, std::vector<Eigen::Vector3d>> xyz;
  std::vector<std::map<int, std::vector<Eigen::Vector2d>>> px(rec.names.size());
  std::vector<double> extra;
  for (size_t i : still) {
    const Instant& in = rec.instants[i];
    extra.push_back(ExtraPoints(in, labels[i]));
    for (const auto& [id, p] : labels[i]) {
      xyz[id].push_back(in.points[p].xyz);
      for (size_t b : in.points[p].blobs) px[in.blobs[b].camera][id].push_back(in.blobs[b].raw);
    }
  }
  Averages out;
  out.extra_blobs = static_cast<int>(std::lround(Median(extra)));
  // A point labelled in fewer than half the stills is not trusted.
  const size_t need = std::max<size_t>(1, (still.size() + 1) / 2);
  for (const auto& [id, v] : xyz) {
    if (v.size() < need) continue;
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    for (const auto& x : v) mean += x;
    mean /= static_cast<double>(v.size());
    double sum2 = 0;
    for (const auto& x : v) sum2 += (x - mean).squaredNorm();
    out.xyz[id] = mean;
    out.sd_mm[id] = std::sqrt(sum2 / static_cast<double>(std::max<size_t>(v.size() - 1, 1)));
  }
  for (size_t c = 0; c < rec.names.size(); ++c) {
    core::PointObservations obs;
    obs.camera = rec.names[c];
    obs.width = cal.cameras[rec.cam_index[c]].width();
    obs.height = cal.cameras[rec.cam_index[c]].height();
    for (const auto& [id, v] : px[c]) {
      if (!out.xyz.count(id)) continue;
      Eigen::Vector2d mean = Eigen::Vector2d::Zero();
      for (const auto& x : v) mean += x;
      obs.points[id] = mean / static_cast<double>(v.size());
    }
    out.pixels.push_back(std::move(obs));
  }
  return out;
}

// Ground plane: origin at the corner marker (lowered by the marker
// height), x through the x marker, z normal to the three on the cameras'
// side, y = z x x.
Result<core::RigidTransform> GroundPlaneAxes(const std::map<int, Eigen::Vector3d>& xyz,
                                             const core::PointSet& frame) {
  // The frame is GroundPlane::Frame(): the origin at x = y = 0, the x arm
  // on y = 0.
  int o = -1, x = -1, y = -1;
  for (const auto& [id, p] : frame.points) {
    if (std::abs(p.x()) < 1e-9 && std::abs(p.y()) < 1e-9)
      o = id;
    else if (std::abs(p.y()) < 1e-9)
      x = id;
    else if (std::abs(p.x()) < 1e-9)
      y = id;
  }
  if (o < 0 || x < 0 || y < 0 || !xyz.count(o) || !xyz.count(x) || !xyz.count(y))
    return Fail("ground plane: all three markers (origin, x arm, y arm) must be labelled");
  const Eigen::Vector3d ex = (xyz.at(x) - xyz.at(o)).normalized();
  const Eigen::Vector3d ez = ex.cross(xyz.at(y) - xyz.at(o)).normalized();
  const Eigen::Vector3d ey = ez.cross(ex);
  core::RigidTransform world_from_old;
  world_from_old.rotation.row(0) = ex.transpose();
  world_from_old.rotation.row(1) = ey.transpose();
  world_from_old.rotation.row(2) = ez.transpose();
  const Eigen::Vector3d origin = xyz.at(o) - frame.points.at(o).z() * ez;
  world_from_old.translation = -(world_from_old.rotation * origin);
  return world_from_old;
}

// world_from_old: the rigid fit (refined on the averaged pixels when
// options.alignment asks for it) or the ground plane's axes, and the
// residual figures.
core::Status Align(const Averages& avg, const core::PointSet& frame, const core::Calibration& cal,
                   const FrameCaptureOptions& options, FrameCaptureResult* out) {
  std::vector<Eigen::Vector3d> from, to;
  for (const auto& [id, p] : avg.xyz) {
    from.push_back(p);
    to.push_back(frame.points.at(id));
  }
  if (options.ground_plane) {
    auto axes = GroundPlaneAxes(avg.xyz, frame);
    if (!axes.ok()) return axes.error();
    out->world_from_old = *axes;
  } else {
    auto fit = core::FitRigidTransform(from, to);
    if (!fit.ok()) return Fail("world frame: " + fit.error().message);
    out->world_from_old = *fit;
    Progress(options, "world frame: rigid least-squares fit of " + std::to_string(from.size()) +
                          " averaged points to the frame");
  }
  out->alignment = options.alignment;
  if (!options.ground_plane && options.alignment == FrameAlignmentMethod::kMaximumLikelihood) {
    FrameAlignmentOptions ml;
    ml.huber_px = options.huber_px;
    ml.max_iterations = options.max_iterations;
    out->refinement = RefineWorldFromRef(cal.cameras, frame, avg.pixels, ml, &out->world_from_old);
    Progress(options, "world frame refinement: " + out->refinement.message);
  }
  double sum2 = 0;
  Eigen::Matrix3Xd src(3, from.size()), dst(3, from.size());
  size_t i = 0;
  for (const auto& [id, p] : avg.xyz) {
    const double e = (out->world_from_old * p - frame.points.at(id)).norm();
    out->point_error_mm[id] = e;
    sum2 += e * e;
    src.col(static_cast<Eigen::Index>(i)) = from[i];
    dst.col(static_cast<Eigen::Index>(i)) = to[i];
    ++i;
  }
  out->alignment_rms_mm = std::sqrt(sum2 / static_cast<double>(from.size()));
  // Umeyama (1991) eq. (42)-(43): scale of the similarity, a cross-check of
  // the calibration's scale (the wand's) against the frame's.
  out->frame_scale = Eigen::umeyama(src, dst, true).topLeftCorner<3, 3>().col(0).norm();
  return core::OkStatus();
}

Eigen::Vector3d MeanCameraCentre(const core::Calibration& cal) {
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (const auto& cam : cal.cameras) c += cam.CentreInWorld();
  return c / static_cast<double>(std::max<size_t>(cal.cameras.size(), 1));
}

}  // namespace

Result<FrameCaptureResult> CalibrateWorldFromRecording(
    const std::vector<core::FrameMessage>& frames, const core::Calibration& calibration,
    const core::PointSet& frame, const FrameCaptureOptions& options) {
  STATION_RETURN_IF_ERROR(options.Validate());
  if (options.ground_plane && frame.points.size() != 3)
    return Fail("a ground plane has 3 markers, the frame given has " +
                std::to_string(frame.points.size()));
  const int min_points = options.ground_plane ? 3 : 4;
  if (static_cast<int>(frame.points.size()) < min_points)
    return Fail("the frame has " + std::to_string(frame.points.size()) + " points, " +
                std::to_string(min_points) + " needed");
  auto rec = TriangulateRecording(frames, calibration, options);
  if (!rec.ok()) return rec.error();
  Progress(options, std::to_string(rec->instants.size()) + " capture instants of " +
                        std::to_string(rec->names.size()) + " cameras");
  std::optional<Eigen::Vector3d> above;
  if (options.ground_plane) above = MeanCameraCentre(calibration);
  auto labels = LabelInstants(*rec, frame, options, min_points, above);
  if (!labels.ok()) return labels.error();
  FrameCaptureResult out;
  out.instants = static_cast<int>(rec->instants.size());
  for (const auto& l : *labels) out.labelled_instants += !l.empty();
  if (out.labelled_instants < options.min_stills) {
    return Fail("the frame is labelled in only " + std::to_string(out.labelled_instants) + " of " +
                std::to_string(out.instants) + " capture instants, " +
                std::to_string(options.min_stills) + " still ones needed");
  }
  const std::vector<size_t> still = StillInstants(*rec, *labels, options);
  out.stills_used = static_cast<int>(still.size());
  if (out.stills_used < options.min_stills) {
    return Fail("the frame moved: only " + std::to_string(still.size()) + " of " +
                std::to_string(out.labelled_instants) + " labelled instants lie within " +
                Mm(options.max_motion_mm) + " mm of its median position, " +
                std::to_string(options.min_stills) + " needed; hold it still");
  }
  Progress(options, std::to_string(still.size()) + " still instants of " +
                        std::to_string(out.labelled_instants) + " labelled");
  const Averages avg = Average(*rec, *labels, still, calibration);
  if (static_cast<int>(avg.xyz.size()) < min_points) {
    return Fail("too few frame points labelled: " + std::to_string(avg.xyz.size()) + " of " +
                std::to_string(frame.points.size()) + " in most still instants, " +
                std::to_string(min_points) + " needed");
  }
  out.points_in_old_world = avg.xyz;
  out.point_sd_mm = avg.sd_mm;
  out.extra_blobs = avg.extra_blobs;
  for (const auto& [id, p] : frame.points) {
    if (!avg.xyz.count(id)) out.missing_ids.push_back(id);
  }
  STATION_RETURN_IF_ERROR(Align(avg, frame, calibration, options, &out));
  out.calibration = ReexpressCalibration(calibration, out.world_from_old);
  return out;
}

}  // namespace station::calib
