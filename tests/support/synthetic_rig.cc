// Synthetic rig geometry and presets, observations, recordings and the
// Cramér-Rao tip-error floor.
#include "tests/support/synthetic_rig.h"

#include <Eigen/Dense>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>

#include "core/check.h"

namespace station::testing {
namespace {

constexpr double kDegToRad = M_PI / 180.0;

std::vector<std::string> NumberedNames(int n) {
  std::vector<std::string> names;
  for (int i = 0; i < n; ++i) names.push_back("cam" + std::to_string(i));
  return names;
}

std::string DefaultName(int i) {
  const char* names[] = {"left", "right", "top", "back", "cam5", "cam6", "cam7", "cam8"};
  return i < 8 ? names[i] : "cam" + std::to_string(i + 1);
}

core::Intrinsics DefaultIntrinsics(const RigOptions& o) {
  core::Intrinsics in;
  in.width = o.width;
  in.height = o.height;
  in.K << o.focal_px, 0, (o.width - 1) / 2.0 + 3.5, 0, o.focal_px * 1.002,
      (o.height - 1) / 2.0 - 2.5, 0, 0, 1;
  if (o.distortion) in.distortion = PiCameraV2Distortion();
  return in;
}

// A frame message of `camera` with the markers' pixels and blob area.
core::FrameMessage FrameOf(const std::string& camera, int64_t seq, int64_t t_us,
                           const std::map<int, Eigen::Vector2d>& pixels, double area) {
  core::FrameMessage f;
  f.camera = camera;
  f.seq = seq;
  f.t_us = t_us;
  for (const auto& [id, px] : pixels) f.markers.push_back({id, px.x(), px.y(), area});
  return f;
}

}  // namespace

core::Distortion PiCameraV2Distortion() { return {0.12, -0.25, 5e-4, -3e-4, 0.10}; }
core::Distortion CalibRigDistortion() { return {0.14, -0.32, 0.0009, -0.0006, 0.15}; }
core::Distortion ServerRigDistortion() { return {-0.12, 0.05, 0.0005, -0.0003, 0.0}; }

core::Intrinsics CalibRigIntrinsics() {
  core::Intrinsics in;
  in.width = 1920;
  in.height = 1080;
  in.K << 1400.0, 0.0, 963.5, 0.0, 1401.5, 538.2, 0.0, 0.0, 1.0;
  in.distortion = CalibRigDistortion();
  return in;
}

Eigen::Vector3d WorkspaceCentre() { return {270.0, -20.0, 30.0}; }

core::RigidTransform LookAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target,
                            const Eigen::Vector3d& up) {
  const Eigen::Vector3d z = (target - eye).normalized();
  Eigen::Vector3d x = z.cross(up);
  if (x.norm() < 1e-6) x = Eigen::Vector3d::UnitX();  // looking along `up`
  x.normalize();
  const Eigen::Vector3d y = z.cross(x);
  core::RigidTransform camera_from_world;
  camera_from_world.rotation.row(0) = x.transpose();
  camera_from_world.rotation.row(1) = y.transpose();
  camera_from_world.rotation.row(2) = z.transpose();
  camera_from_world.translation = -camera_from_world.rotation * eye;
  return camera_from_world;
}

RigOptions CalibRigOptions(int num_cameras) {
  RigOptions o;
  o.num_cameras = num_cameras;
  o.distance_mm = 1000.0;
  o.centre_azimuth_deg = 90.0;
  // cam0 first on the left as seen from the frame, then clockwise.
  const double span_deg = num_cameras <= 2 ? 60.0 : 200.0;
  o.spread_deg = num_cameras > 1 ? -span_deg / (num_cameras - 1) : 0.0;
  o.intrinsics = CalibRigIntrinsics();
  o.names = NumberedNames(num_cameras);
  return o;
}

std::vector<core::Camera> CalibRigCameras(int num_cameras) {
  return MakeRig(CalibRigOptions(num_cameras)).cameras;
}

RigOptions ServerRigOptions(int num_cameras) {
  RigOptions o;
  o.num_cameras = num_cameras;
  o.distance_mm = 900.0;
  o.spread_deg = 60.0;
  core::Intrinsics in;
  in.width = o.width;
  in.height = o.height;
  const double f = 1450.0;
  in.K << f, 0, (o.width - 1) / 2.0, 0, f, (o.height - 1) / 2.0, 0, 0, 1;
  in.distortion = ServerRigDistortion();
  o.intrinsics = in;
  if (num_cameras != 2) o.names = NumberedNames(num_cameras);
  o.rms_px = 0.25;
  return o;
}

Rig MakeRig(const RigOptions& o) {
  Rig rig;
  const core::Intrinsics in = o.intrinsics.value_or(DefaultIntrinsics(o));
  for (int i = 0; i < o.num_cameras; ++i) {
    const double azimuth =
        (o.centre_azimuth_deg + (i - (o.num_cameras - 1) / 2.0) * o.spread_deg) * kDegToRad;
    const double elev = o.elevation_deg * kDegToRad;
    const Eigen::Vector3d eye =
        rig.workspace_centre + o.distance_mm * Eigen::Vector3d(std::cos(elev) * std::cos(azimuth),
                                                               std::cos(elev) * std::sin(azimuth),
                                                               std::sin(elev));
    const std::string name =
        i < static_cast<int>(o.names.size()) ? o.names[static_cast<size_t>(i)] : DefaultName(i);
    rig.cameras.push_back(
        core::Camera::FromModel(name, in, LookAt(eye, rig.workspace_centre), o.rms_px));
  }
  return rig;
}

core::Calibration RigCalibration(const Rig& rig) { return core::Calibration{rig.cameras}; }

core::PointSet ThesisFrame() {
  core::PointSet set;
  const double table1[12][3] = {{114.2, 11.4, -36.0},  {267.4, 10.6, -37.3}, {421.2, 11.4, -35.8},
                                {121.9, -16.2, 23.4},  {274.3, -15.7, 22.8}, {418.2, -16.0, 24.0},
                                {123.2, -18.9, 60.4},  {272.9, -20.3, 58.4}, {419.3, -20.4, 61.5},
                                {119.1, -49.0, 98.37}, {270.2, -48.7, 98.3}, {423.4, -48.6, 99.1}};
  for (int i = 0; i < 12; ++i)
    set.points[i + 1] = Eigen::Vector3d(table1[i][0], table1[i][1], table1[i][2]);
  return set;
}

core::RigidTransform RandomToolPose(const Rig& rig, std::mt19937& rng, double fraction) {
  std::uniform_real_distribution<double> u(-0.5, 0.5);
  std::uniform_real_distribution<double> angle(0.0, 2.0 * M_PI);
  std::uniform_real_distribution<double> tilt(0.0, 35.0 * kDegToRad);
  // The markers (the tracked part) fill the workspace; the tip follows.
  const Eigen::Vector3d markers_centre =
      rig.workspace_centre + fraction * rig.workspace_mm * Eigen::Vector3d(u(rng), u(rng), u(rng));
  // Tool +y (tip -> markers) points up, tilted, then spun about its own axis.
  const Eigen::Matrix3d up =
      Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitX()).toRotationMatrix();
  const Eigen::Vector3d tilt_axis(std::cos(angle(rng)), std::sin(angle(rng)), 0.0);
  const Eigen::Matrix3d R =
      Eigen::AngleAxisd(tilt(rng), tilt_axis.normalized()).toRotationMatrix() *
      Eigen::AngleAxisd(angle(rng), Eigen::Vector3d::UnitZ()).toRotationMatrix() * up;
  const Eigen::Vector3d centroid_in_tool(0.0, 198.1, 16.553);  // mean of the probe's markers
  return {R, markers_centre - R * centroid_in_tool};
}

Rig BumpedCamera(const Rig& rig, size_t camera, double deg) {
  Rig out = rig;
  const core::Camera& cam = rig.cameras.at(camera);
  core::RigidTransform pose = cam.camera_from_world();
  const Eigen::Vector3d centre = cam.CentreInWorld();
  pose.rotation = Eigen::AngleAxisd(deg * M_PI / 180.0, Eigen::Vector3d(0.3, 1.0, 0.2).normalized())
                      .toRotationMatrix() *
                  pose.rotation;
  pose.translation = -pose.rotation * centre;
  out.cameras[camera] = core::Camera::FromModel(cam.name(), cam.intrinsics(), pose, cam.rms_px());
  return out;
}

core::RigidTransform ScriptedProbePose(const Rig& rig, double t_s) {
  const double w = 2.0 * M_PI / 8.0;  // one figure-eight every 8 s
  const Eigen::Vector3d tip =
      rig.workspace_centre + Eigen::Vector3d(80.0 * std::sin(w * t_s), 50.0 * std::sin(2 * w * t_s),
                                             30.0 * std::sin(0.5 * w * t_s));
  // Tool y axis (the shaft, tip to markers) mostly up; marker plane towards the cameras.
  const Eigen::Matrix3d r =
      (Eigen::AngleAxisd(0.3 * std::sin(0.7 * t_s), Eigen::Vector3d::UnitZ()) *
       Eigen::AngleAxisd(M_PI / 2 + 0.2 * std::sin(0.5 * t_s), Eigen::Vector3d::UnitX()))
          .toRotationMatrix();
  return core::RigidTransform{r, tip - r * rig.tool.tip_in_tool};
}

std::vector<core::RigidTransform> PivotToolPoses(const core::ToolDefinition& tool,
                                                 const Eigen::Vector3d& pivot, int n,
                                                 double max_tilt_deg, std::mt19937& rng,
                                                 double max_spin_deg) {
  std::uniform_real_distribution<double> azimuth(0.0, 2.0 * M_PI);
  std::uniform_real_distribution<double> tilt(0.0, max_tilt_deg * kDegToRad);
  std::uniform_real_distribution<double> spin(-max_spin_deg * kDegToRad, max_spin_deg * kDegToRad);
  const Eigen::Matrix3d up =
      Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitX()).toRotationMatrix();
  std::vector<core::RigidTransform> poses;
  for (int i = 0; i < n; ++i) {
    const double a = azimuth(rng);
    const Eigen::Matrix3d R =
        Eigen::AngleAxisd(tilt(rng), Eigen::Vector3d(std::cos(a), std::sin(a), 0.0))
            .toRotationMatrix() *
        Eigen::AngleAxisd(spin(rng), Eigen::Vector3d::UnitZ()).toRotationMatrix() * up;
    poses.push_back({R, pivot - R * tool.tip_in_tool});
  }
  return poses;
}

std::map<int, Eigen::Vector2d> ObservePoints(const core::Camera& camera,
                                             const std::map<int, Eigen::Vector3d>& points,
                                             double noise_px, std::mt19937& rng) {
  std::normal_distribution<double> noise(0.0, noise_px);
  std::map<int, Eigen::Vector2d> out;
  for (const auto& [id, p] : points) {
    auto px = camera.Project(p);
    if (!px) continue;
    Eigen::Vector2d noisy = *px;
    if (noise_px > 0) noisy += Eigen::Vector2d(noise(rng), noise(rng));
    if (camera.Contains(noisy)) out[id] = noisy;
  }
  return out;
}

core::PointObservations ObservationsOf(const core::Camera& camera, const core::PointSet& points,
                                       double noise_px, std::mt19937& rng) {
  core::PointObservations obs;
  obs.camera = camera.name();
  obs.width = camera.width();
  obs.height = camera.height();
  obs.points = ObservePoints(camera, points.points, noise_px, rng);
  return obs;
}

std::map<int, Eigen::Vector2d> ObserveMarkers(const core::Camera& camera,
                                              const core::ToolDefinition& tool,
                                              const core::RigidTransform& world_from_tool,
                                              double noise_px, std::mt19937& rng) {
  std::map<int, Eigen::Vector3d> world;
  for (const auto& [id, p] : tool.markers_in_tool) world[id] = world_from_tool * p;
  return ObservePoints(camera, world, noise_px, rng);
}

core::FrameMessage ObserveFrame(const Rig& rig, size_t camera,
                                const core::RigidTransform& world_from_tool, int64_t seq,
                                int64_t t_us, double noise_px, std::mt19937& rng) {
  const core::Camera& c = rig.cameras.at(camera);
  return FrameOf(c.name(), seq, t_us, ObserveMarkers(c, rig.tool, world_from_tool, noise_px, rng),
                 300.0);
}

core::FrameMessage ObserveTools(const Rig& rig, size_t camera,
                                const std::vector<core::ToolDefinition>& tools,
                                const std::vector<core::RigidTransform>& world_from_tools,
                                int64_t seq, int64_t t_us, double noise_px, std::mt19937& rng,
                                double occlusion_px) {
  STATION_CHECK(tools.size() == world_from_tools.size(), "ObserveTools: one pose per tool");
  const core::Camera& c = rig.cameras.at(camera);
  struct Blob {
    int id;
    Eigen::Vector2d px;
    double depth_mm;
  };
  std::vector<Blob> blobs;
  for (size_t t = 0; t < tools.size(); ++t) {
    for (const auto& [id, px] : ObserveMarkers(c, tools[t], world_from_tools[t], noise_px, rng)) {
      const Eigen::Vector3d x = world_from_tools[t] * tools[t].markers_in_tool.at(id);
      blobs.push_back({id, px, (x - c.CentreInWorld()).norm()});
    }
  }
  core::FrameMessage f = FrameOf(c.name(), seq, t_us, {}, 300.0);
  for (size_t i = 0; i < blobs.size(); ++i) {
    const bool hidden = std::any_of(blobs.begin(), blobs.end(), [&](const Blob& other) {
      return &other != &blobs[i] && other.depth_mm < blobs[i].depth_mm &&
             (other.px - blobs[i].px).norm() < occlusion_px;
    });
    if (!hidden) f.markers.push_back({blobs[i].id, blobs[i].px.x(), blobs[i].px.y(), 300.0});
  }
  return f;
}

std::vector<core::FrameMessage> RecordTool(const Rig& rig, const core::ToolDefinition& tool,
                                           const std::vector<core::RigidTransform>& poses,
                                           double noise_px, std::mt19937& rng, int64_t period_us) {
  std::vector<core::FrameMessage> frames;
  for (size_t i = 0; i < poses.size(); ++i) {
    for (size_t c = 0; c < rig.cameras.size(); ++c) {
      const int64_t t_us =
          1'000'000 + static_cast<int64_t>(i) * period_us + static_cast<int64_t>(c) * 3'000;
      frames.push_back(FrameOf(rig.cameras[c].name(), static_cast<int64_t>(i), t_us,
                               ObserveMarkers(rig.cameras[c], tool, poses[i], noise_px, rng),
                               40.0));
    }
  }
  return frames;
}

std::vector<core::FrameMessage> WandRecording(const std::vector<core::Camera>& cameras,
                                              double wand_mm, int instants, double noise_px,
                                              unsigned seed, bool planar, int visible_cameras) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::normal_distribution<double> noise(0.0, noise_px);
  std::vector<core::FrameMessage> frames;
  for (int i = 0; i < instants; ++i) {
    const Eigen::Vector3d mid = WorkspaceCentre() + Eigen::Vector3d(u(rng) * 200, u(rng) * 200,
                                                                    planar ? 0.0 : u(rng) * 200);
    Eigen::Vector3d dir(u(rng), u(rng), planar ? 0.0 : u(rng));
    dir.normalize();
    const Eigen::Vector3d a = mid + dir * (wand_mm / 2), b = mid - dir * (wand_mm / 2);
    for (size_t c = 0; c < cameras.size(); ++c) {
      core::FrameMessage f;
      f.camera = cameras[c].name();
      f.seq = i;
      f.t_us = 1'000'000 + i * 33'333 + static_cast<int64_t>(c) * 4'000;
      if (visible_cameras < 0 || static_cast<int>(c) < visible_cameras) {
        int id = 1;
        for (const auto& p : {a, b}) {
          // Unlike ObservePoints, the image test is on the exact pixel
          // (the calib tests' seeded recordings depend on it).
          auto px = cameras[c].Project(p);
          if (px && cameras[c].Contains(*px)) {
            f.markers.push_back({id, px->x() + noise(rng), px->y() + noise(rng), 40.0});
          }
          ++id;
        }
      }
      frames.push_back(f);
    }
  }
  return frames;
}

double TipErrorFloorMm(const std::vector<core::Camera>& cameras, const core::ToolDefinition& tool,
                       const core::RigidTransform& pose, double noise_px) {
  // Pose perturbation: world_from_tool(d) = (exp([w]) R, t + v), d = (w, v).
  auto perturbed = [&](const Eigen::Matrix<double, 6, 1>& d) {
    core::RigidTransform p = pose;
    const double angle = d.head<3>().norm();
    if (angle > 0)
      p.rotation = Eigen::AngleAxisd(angle, d.head<3>() / angle).toRotationMatrix() * pose.rotation;
    p.translation += d.tail<3>();
    return p;
  };
  const size_t rows = 2 * cameras.size() * tool.markers_in_tool.size();
  Eigen::MatrixXd J(rows, 6);
  constexpr double h = 1e-6;
  for (int k = 0; k < 6; ++k) {
    Eigen::Matrix<double, 6, 1> dp = Eigen::Matrix<double, 6, 1>::Zero(), dm = dp;
    dp(k) = h;
    dm(k) = -h;
    const core::RigidTransform pp = perturbed(dp), pm = perturbed(dm);
    Eigen::Index row = 0;
    for (const auto& cam : cameras) {
      for (const auto& [id, m] : tool.markers_in_tool) {
        const auto a = cam.Project(pp * m), b = cam.Project(pm * m);
        J.block<2, 1>(row, k) =
            (a && b) ? Eigen::Vector2d((*a - *b) / (2 * h)) : Eigen::Vector2d::Zero();
        row += 2;
      }
    }
  }
  const Eigen::Matrix<double, 6, 6> covariance =
      noise_px * noise_px * (J.transpose() * J).inverse();
  // Tip = exp([w]) R tip_tool + t + v  =>  d tip / d(w, v) = [-[R tip_tool]x, I].
  const Eigen::Vector3d r = pose.rotation * tool.tip_in_tool;
  Eigen::Matrix<double, 3, 6> Jtip;
  Eigen::Matrix3d skew;
  skew << 0, -r.z(), r.y(), r.z(), 0, -r.x(), -r.y(), r.x(), 0;
  Jtip << -skew, Eigen::Matrix3d::Identity();
  return std::sqrt((Jtip * covariance * Jtip.transpose()).trace());
}

}  // namespace station::testing
