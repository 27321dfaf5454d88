// Frame set -> tool pose.
#include "server/tracking/pose_estimator.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdio>
#include <limits>
#include <map>
#include <set>
#include <string>
#include <utility>

namespace station::server::tracking {
namespace {

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

// Bounds on the work for duplicate ids: blobs per id per camera, hypotheses
// per id, and combinations of hypotheses fitted to the tool.
constexpr size_t kMaxCandidates = 4;
constexpr size_t kMaxHypotheses = 4;
constexpr size_t kMaxCombinations = 256;
// Fit RMS differences below this are noise: the blobs' quality decides.
constexpr double kFitTieMm = 0.25;

std::string Fixed1(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.1f", v);
  return buf;
}

std::string IdList(const std::vector<int>& ids) {
  std::string s = ids.size() == 1 ? "marker " : "markers ";
  for (size_t i = 0; i < ids.size(); ++i) s += (i ? ", " : "") + std::to_string(ids[i]);
  return s;
}

}  // namespace

// The fit of the chosen tracks: `loose` without the RMS gate (for the
// reason), `fit` when it passes the gate.
struct PoseEstimator::FitChoice {
  std::optional<core::ToolPose> fit;
  std::optional<core::ToolPose> loose;
};

core::Status PoseEstimatorOptions::Validate() const {
  if (!(outlier_factor >= 1.0)) return core::Fail("outlier factor must be >= 1");
  if (!(outlier_min_px > 0)) return core::Fail("outlier threshold must be > 0 px");
  if (!(max_marker_rms_px > 0)) return core::Fail("max marker RMS must be > 0 px");
  if (!(fit.max_rms_mm > 0)) return core::Fail("max fit RMS must be > 0 mm");
  if (!(fit.outlier_threshold_mm > 0)) return core::Fail("marker outlier threshold must be > 0 mm");
  if (filter_reset_us < 0) return core::Fail("filter reset time must be >= 0 us");
  STATION_RETURN_IF_ERROR(refinement.Validate());
  STATION_RETURN_IF_ERROR(tip_filter.Validate());
  STATION_RETURN_IF_ERROR(rotation_filter.Validate());
  return core::OkStatus();
}

PoseEstimator::PoseEstimator(std::vector<core::Camera> cameras, core::ToolDefinition tool,
                             PoseEstimatorOptions options)
    : cameras_(std::move(cameras)),
      tool_(std::move(tool)),
      options_(options),
      tip_filter_(options.tip_filter),
      rotation_filter_(options.rotation_filter) {}

PoseEstimator::Candidates PoseEstimator::CollectCandidates(const FrameSet& set) const {
  Candidates candidates;
  for (const auto& f : set.frames) {
    STATION_CHECK(f.camera_index < cameras_.size(), "pose estimator: camera index out of range");
    const core::Camera& camera = cameras_[f.camera_index];
    for (size_t i = 0; i < f.frame.markers.size(); ++i) {
      const core::MarkerObservation& m = f.frame.markers[i];
      if (!tool_.markers_in_tool.count(m.id)) continue;
      auto ideal = camera.Undistort(Eigen::Vector2d(m.u, m.v));
      if (!ideal.ok()) continue;  // a centroid the lens model cannot invert
      candidates[m.id][f.camera_index].push_back(
          {f.camera_index, *ideal, m.quality.value_or(0.5), i});
    }
  }
  for (auto& [id, per_camera] : candidates) {
    for (auto& [c, views] : per_camera) {
      std::stable_sort(views.begin(), views.end(),
                       [](const View& a, const View& b) { return a.quality > b.quality; });
      if (views.size() > kMaxCandidates) views.resize(kMaxCandidates);
    }
  }
  return candidates;
}

PoseEstimator::Tracks PoseEstimator::BuildTracks(
    const Candidates& candidates, int* rejected_views,
    std::map<int, std::vector<MarkerTrack>>* hypotheses) const {
  Tracks tracks;
  for (const auto& [id, per_camera] : candidates) {
    MarkerTrack track;
    const bool ambiguous = std::any_of(per_camera.begin(), per_camera.end(),
                                       [](const auto& entry) { return entry.second.size() > 1; });
    if (!ambiguous) {
      for (const auto& [c, views] : per_camera) track.views.push_back(views.front());
      if (track.views.size() >= 2) TriangulateTrack(track, rejected_views);
      tracks[id] = std::move(track);
      continue;
    }
    track.ambiguous = true;
    auto found = Hypotheses(per_camera, &track.refused_rms_px);
    if (!found.empty()) (*hypotheses)[id] = std::move(found);
    tracks[id] = std::move(track);
  }
  return tracks;
}

std::vector<PoseEstimator::MarkerTrack> PoseEstimator::Hypotheses(
    const std::map<size_t, std::vector<View>>& per_camera,
    std::optional<double>* best_refused_rms_px) const {
  std::vector<const std::vector<View>*> cams;
  for (const auto& [c, views] : per_camera) cams.push_back(&views);
  // A third camera's blob joins a pair's point when it lies this close to
  // its projection; TriangulateTrack then tests it as any view.
  const double join_px = 2.0 * std::max(options_.max_marker_rms_px, options_.outlier_min_px);
  std::vector<MarkerTrack> found;
  std::set<std::vector<std::pair<size_t, size_t>>> seen;
  for (size_t a = 0; a < cams.size(); ++a) {
    for (size_t b = a + 1; b < cams.size(); ++b) {
      for (const View& va : *cams[a]) {
        for (const View& vb : *cams[b]) {
          auto pair = TriangulateViews({va, vb});
          if (!pair) continue;
          if (pair->rms_px > options_.max_marker_rms_px) {
            if (!*best_refused_rms_px || pair->rms_px < **best_refused_rms_px)
              *best_refused_rms_px = pair->rms_px;
            continue;
          }
          MarkerTrack track;
          track.ambiguous = true;
          for (size_t c = 0; c < cams.size(); ++c) {
            if (c == a || c == b) {
              track.views.push_back(c == a ? va : vb);
              continue;
            }
            const core::Matrix34d& P = cameras_[cams[c]->front().camera_index].ideal_projection();
            const auto px = core::ProjectWithMatrix(P, pair->point_in_world);
            const View* nearest = nullptr;
            double nearest_px = join_px;
            for (const View& v : *cams[c]) {
              const double e = px ? (*px - v.ideal_px).norm() : join_px;
              if (e < nearest_px) nearest = &v, nearest_px = e;
            }
            if (nearest) track.views.push_back(*nearest);
          }
          TriangulateTrack(track, nullptr);
          if (!track.point) continue;
          std::vector<std::pair<size_t, size_t>> key;
          for (const View& v : track.kept) key.emplace_back(v.camera_index, v.blob);
          if (seen.insert(key).second) found.push_back(std::move(track));
        }
      }
    }
  }
  // Best first: more agreeing cameras, then the lower reprojection RMS.
  std::sort(found.begin(), found.end(), [](const MarkerTrack& x, const MarkerTrack& y) {
    if (x.kept.size() != y.kept.size()) return x.kept.size() > y.kept.size();
    return x.point->rms_px < y.point->rms_px;
  });
  if (found.size() > kMaxHypotheses) found.resize(kMaxHypotheses);
  return found;
}

std::optional<core::Triangulated> PoseEstimator::TriangulateViews(
    const std::vector<View>& views) const {
  std::vector<core::ViewObservation> obs;
  obs.reserve(views.size());
  for (const auto& v : views)
    obs.push_back({cameras_[v.camera_index].ideal_projection(), v.ideal_px});
  return core::Triangulate(obs, options_.triangulation);
}

void PoseEstimator::TriangulateTrack(MarkerTrack& track, int* rejected_views) const {
  std::vector<View> kept = track.views;
  auto point = TriangulateViews(kept);
  // Outlier views: only when some residual is suspicious (the common case costs
  // one triangulation). The test uses the point triangulated without the
  // suspect, since a bad view drags the joint solution and inflates the
  // residuals of the good ones (a median of those would hide it).
  while (point && kept.size() >= 3 &&
         *std::max_element(point->residuals_px.begin(), point->residuals_px.end()) >
             options_.outlier_min_px) {
    std::optional<core::Triangulated> best_rest;
    size_t best_i = 0;
    for (size_t i = 0; i < kept.size(); ++i) {
      std::vector<View> others = kept;
      others.erase(others.begin() + static_cast<std::ptrdiff_t>(i));
      auto rest = TriangulateViews(others);
      if (rest && (!best_rest || rest->rms_px < best_rest->rms_px)) {
        best_rest = rest;
        best_i = i;
      }
    }
    if (!best_rest) break;
    const View& suspect = kept[best_i];
    const auto suspect_px = core::ProjectWithMatrix(
        cameras_[suspect.camera_index].ideal_projection(), best_rest->point_in_world);
    const double suspect_error = suspect_px ? (*suspect_px - suspect.ideal_px).norm()
                                            : std::numeric_limits<double>::infinity();
    const double threshold = std::max(options_.outlier_factor * Median(best_rest->residuals_px),
                                      options_.outlier_min_px);
    if (suspect_error <= threshold) break;
    kept.erase(kept.begin() + static_cast<std::ptrdiff_t>(best_i));
    point = best_rest;
    if (rejected_views) ++*rejected_views;
  }
  if (!point) {
    track.rays_failed = true;
    return;
  }
  if (point->rms_px > options_.max_marker_rms_px) {
    track.refused_rms_px = point->rms_px;
    return;
  }
  track.point = std::move(point);
  track.kept = std::move(kept);
}

core::RigidTransform PoseEstimator::Refine(const Tracks& tracks, const std::vector<int>& markers,
                                           const core::RigidTransform& world_from_tool) const {
  // The views kept by triangulation (outlier views stay out) of the markers
  // the fit kept; the Huber loss damps a bad blob that passed the gates.
  std::vector<core::PoseView> views;
  for (int id : markers) {
    for (const View& v : tracks.at(id).kept) {
      views.push_back(
          {cameras_[v.camera_index].ideal_projection(), tool_.markers_in_tool.at(id), v.ideal_px});
    }
  }
  auto refined = core::RefinePoseOnReprojection(views, world_from_tool, options_.refinement);
  // No refinement (e.g. 3 markers in 1 camera each is not a pose): the fit's.
  return refined.ok() ? refined->world_from_model : world_from_tool;
}

void PoseEstimator::Filter(int64_t t_us, Eigen::Vector3d& tip, Eigen::Quaterniond& rotation) {
  if (last_visible_t_us_ && t_us - *last_visible_t_us_ > options_.filter_reset_us) {
    tip_filter_.Reset();
    rotation_filter_.Reset();
  }
  const double t_s = static_cast<double>(t_us) * 1e-6;
  tip = tip_filter_.Filter(tip, t_s);
  rotation = rotation_filter_.Filter(rotation, t_s);
}

namespace {

// How good a fit of one combination of hypotheses is, for ChooseAndFit.
struct FitScore {
  bool passes = false;
  size_t markers = 0;
  size_t views = 0;
  double quality = 0;
  double rms_mm = std::numeric_limits<double>::infinity();
};

// Consistent with the gate first, then more markers and agreeing views;
// fits within kFitTieMm of each other are told apart by the blobs' quality.
bool Better(const FitScore& a, const FitScore& b) {
  if (a.passes != b.passes) return a.passes;
  if (a.markers != b.markers) return a.markers > b.markers;
  if (a.views != b.views) return a.views > b.views;
  if (std::abs(a.rms_mm - b.rms_mm) > kFitTieMm) return a.rms_mm < b.rms_mm;
  if (a.quality != b.quality) return a.quality > b.quality;
  return a.rms_mm < b.rms_mm;
}

}  // namespace

PoseEstimator::FitChoice PoseEstimator::ChooseAndFit(
    Tracks& tracks, const std::map<int, std::vector<MarkerTrack>>& hypotheses) const {
  core::ToolFitOptions loose = options_.fit;
  loose.max_rms_mm = std::numeric_limits<double>::infinity();
  // Options per ambiguous id: each hypothesis, or none of them (the last).
  std::vector<std::pair<int, size_t>> ids;  // id, hypotheses considered
  size_t combinations = 1;
  for (const auto& [id, h] : hypotheses) {
    ids.emplace_back(id, h.size());
    combinations *= h.size() + 1;
  }
  while (combinations > kMaxCombinations) {  // drop the weakest hypotheses first
    auto widest = std::max_element(
        ids.begin(), ids.end(), [](const auto& x, const auto& y) { return x.second < y.second; });
    combinations = combinations / (widest->second + 1) * widest->second;
    --widest->second;
  }
  std::map<int, Eigen::Vector3d> fixed;
  for (const auto& [id, track] : tracks)
    if (track.point) fixed[id] = track.point->point_in_world;

  std::vector<size_t> pick(ids.size(), 0), best_pick;
  FitScore best_score;
  std::optional<core::ToolPose> best_fit;
  for (size_t n = 0; n < combinations; ++n) {
    std::map<int, Eigen::Vector3d> markers = fixed;
    std::map<int, const MarkerTrack*> chosen;
    for (size_t k = 0; k < ids.size(); ++k) {
      if (pick[k] == ids[k].second) continue;  // none
      const MarkerTrack& h = hypotheses.at(ids[k].first)[pick[k]];
      markers[ids[k].first] = h.point->point_in_world;
      chosen[ids[k].first] = &h;
    }
    auto fit = core::FitTool(tool_, markers, loose);
    FitScore score;
    if (fit) {
      score = {fit->rms_mm <= options_.fit.max_rms_mm, fit->markers_used.size(), 0, 0, fit->rms_mm};
      for (int id : fit->markers_used) {
        const MarkerTrack& t = chosen.count(id) ? *chosen.at(id) : tracks.at(id);
        score.views += t.kept.size();
        for (const View& v : t.kept) score.quality += v.quality;
      }
    }
    if (n == 0 || Better(score, best_score)) {
      best_score = score;
      best_fit = fit;
      best_pick = pick;
    }
    for (size_t k = 0; k < ids.size() && ++pick[k] > ids[k].second; ++k) pick[k] = 0;
  }
  for (size_t k = 0; k < ids.size(); ++k) {
    if (best_pick[k] < ids[k].second)
      tracks[ids[k].first] = hypotheses.at(ids[k].first)[best_pick[k]];
  }
  FitChoice choice;
  choice.loose = best_fit;
  if (best_score.passes) choice.fit = best_fit;
  return choice;
}

std::string PoseEstimator::Reason(const FrameSet& set, const Candidates& candidates,
                                  const Tracks& tracks,
                                  const std::optional<core::ToolPose>& loose_fit) const {
  if (candidates.empty()) return "no camera saw the tool";
  std::set<size_t> cameras;
  for (const auto& [id, per_camera] : candidates)
    for (const auto& [c, views] : per_camera) cameras.insert(c);
  if (cameras.size() == 1) {
    // The others sent no frame for the instant (late, dropped, or the agent
    // gone): not "turn the tool towards them", which would mislead.
    std::set<size_t> framed;
    for (const auto& f : set.frames) framed.insert(f.camera_index);
    if (framed.size() == 1) {
      std::string missing;
      for (size_t c = 0; c < cameras_.size(); ++c)
        if (!framed.count(c)) missing += (missing.empty() ? "" : ", ") + cameras_[c].name();
      return "no frame from camera " + missing + " for this instant";
    }
    return "only camera " + cameras_[*cameras.begin()].name() + " saw the tool";
  }
  if (loose_fit) {
    return "fit RMS " + Fixed1(loose_fit->rms_mm) + " mm over the " +
           Fixed1(options_.fit.max_rms_mm) + " mm gate";
  }
  int usable = 0, worst_id = 0;
  double worst_px = 0;
  std::vector<int> one_camera, rays, unmatched;
  for (const auto& [id, track] : tracks) {
    if (track.point) ++usable;
    if (track.refused_rms_px && *track.refused_rms_px > worst_px) {
      worst_px = *track.refused_rms_px;
      worst_id = id;
    }
    if (track.point || track.refused_rms_px) continue;
    if (candidates.at(id).size() < 2)
      one_camera.push_back(id);
    else if (track.ambiguous)
      unmatched.push_back(id);
    else if (track.rays_failed)
      rays.push_back(id);
  }
  if (usable >= 3) return "markers too close to a line to fit the tool";
  if (worst_id) {
    return "marker " + std::to_string(worst_id) + " reprojection " + Fixed1(worst_px) +
           " px over the " + Fixed1(options_.max_marker_rms_px) + " px gate";
  }
  if (!one_camera.empty()) return IdList(one_camera) + " seen by one camera only";
  if (!unmatched.empty()) return IdList(unmatched) + ": no blobs agree across cameras";
  if (!rays.empty()) return IdList(rays) + ": camera rays too close to parallel";
  return "only " + std::to_string(usable) + " markers triangulated (3 needed)";
}

std::vector<CameraResidual> PoseEstimator::Residuals(
    const Tracks& tracks, const std::vector<int>& markers,
    const core::RigidTransform& world_from_tool) const {
  std::vector<double> sum2(cameras_.size(), 0.0);
  std::vector<CameraResidual> residuals(cameras_.size());
  for (int id : markers) {
    const Eigen::Vector3d x = world_from_tool * tool_.markers_in_tool.at(id);
    for (const View& v : tracks.at(id).views) {
      const auto px = core::ProjectWithMatrix(cameras_[v.camera_index].ideal_projection(), x);
      if (!px) continue;
      sum2[v.camera_index] += (*px - v.ideal_px).squaredNorm();
      ++residuals[v.camera_index].views;
    }
  }
  for (size_t c = 0; c < cameras_.size(); ++c) {
    if (residuals[c].views) residuals[c].rms_px = std::sqrt(sum2[c] / residuals[c].views);
  }
  return residuals;
}

core::PoseMessage PoseEstimator::Estimate(const FrameSet& set, EstimateDetails* details) {
  core::PoseMessage pose = EstimateRaw(set, details);
  Commit(pose);
  return pose;
}

void PoseEstimator::Commit(core::PoseMessage& pose) {
  if (!pose.visible) return;
  if (options_.filter) Filter(pose.t_us, pose.tip, pose.rotation);
  last_visible_t_us_ = pose.t_us;
}

core::PoseMessage PoseEstimator::EstimateRaw(const FrameSet& set, EstimateDetails* details) const {
  EstimateDetails local;
  EstimateDetails& d = details ? *details : local;
  d = EstimateDetails{};
  core::PoseMessage pose;
  pose.t_us = set.t_us;
  pose.tool = tool_.name;

  const Candidates candidates = CollectCandidates(set);
  for (const auto& camera : cameras_) pose.markers_seen[camera.name()] = 0;
  for (const auto& [id, per_camera] : candidates)
    for (const auto& [c, views] : per_camera) ++pose.markers_seen[cameras_[c].name()];
  std::map<int, std::vector<MarkerTrack>> hypotheses;
  Tracks tracks = BuildTracks(candidates, &d.views_rejected, &hypotheses);
  d.ambiguous_ids = static_cast<int>(std::count_if(
      tracks.begin(), tracks.end(), [](const auto& t) { return t.second.ambiguous; }));
  const FitChoice choice = ChooseAndFit(tracks, hypotheses);
  for (const auto& [id, track] : tracks) d.markers_triangulated += track.point ? 1 : 0;
  if (!choice.fit) {
    pose.reason = Reason(set, candidates, tracks, choice.loose);
    return pose;  // visible = false
  }
  const core::ToolPose& fit = *choice.fit;
  d.rejected_marker = fit.rejected_marker;
  d.raw_rms_mm = fit.rms_mm;
  pose.visible = true;
  pose.rms_mm = fit.rms_mm;
  std::set<size_t> used_cameras;
  for (int id : fit.markers_used) {
    const MarkerTrack& track = tracks.at(id);
    pose.marker_ids.push_back(id);
    pose.markers.push_back(track.point->point_in_world);
    for (const View& v : track.kept) {
      used_cameras.insert(v.camera_index);
      d.used_blobs.emplace_back(v.camera_index, v.blob);
    }
  }
  for (size_t c : used_cameras) pose.cameras.push_back(cameras_[c].name());

  const core::RigidTransform world_from_tool =
      Refine(tracks, fit.markers_used, fit.world_from_tool);
  d.world_from_tool = world_from_tool;
  d.camera_residuals = Residuals(tracks, fit.markers_used, world_from_tool);
  pose.tip = world_from_tool * tool_.tip_in_tool;
  pose.rotation = world_from_tool.Quaternion();
  d.raw_tip = pose.tip;
  return pose;
}

}  // namespace station::server::tracking
