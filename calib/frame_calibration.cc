// Frame calibration: DLT (thesis 4.5) or PnP + robust refinement per camera,
// and the frame points' reconstruction error as the check of the result.
#include "calib/frame_calibration.h"

#include <ceres/ceres.h>

#include <cmath>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <set>

#include "core/dlt.h"
#include "core/triangulation.h"

namespace station::calib {
namespace {

using core::Fail;
using core::Result;

double Rms(const std::vector<double>& values) {
  if (values.empty()) return 0.0;
  double sum2 = 0;
  for (double v : values) sum2 += v * v;
  return std::sqrt(sum2 / static_cast<double>(values.size()));
}

void Report(const FrameCalibrationOptions& options, const std::string& line) {
  if (options.progress) options.progress(line);
}

// Frame points the camera saw, in id order; errors for ids the frame lacks.
Result<std::vector<int>> MatchedIds(const core::PointSet& frame,
                                    const core::PointObservations& obs) {
  std::vector<int> ids;
  for (const auto& [id, uv] : obs.points) {
    if (!frame.points.count(id)) {
      return Fail("camera '" + obs.camera + "': observed point id " + std::to_string(id) +
                  " is not in the calibration frame");
    }
    ids.push_back(id);
  }
  if (ids.size() < 6) {
    return Fail("camera '" + obs.camera + "': " + std::to_string(ids.size()) +
                " frame points observed, at least 6 are needed");
  }
  return ids;
}

}  // namespace

core::Status FrameCalibrationOptions::Validate() const {
  if (!(huber_px > 0)) return Fail("huber_px must be > 0");
  if (max_iterations < 1) return Fail("max_iterations must be >= 1");
  if (!(max_rms_px > 0) || !(max_reconstruction_rms_mm > 0)) return Fail("thresholds must be > 0");
  return core::OkStatus();
}

Result<core::RigidTransform> EstimateCameraPose(const core::Intrinsics& intrinsics,
                                                const std::vector<Eigen::Vector3d>& points_in_world,
                                                const std::vector<Eigen::Vector2d>& pixels,
                                                const FrameCalibrationOptions& options,
                                                SolverSummary* summary) {
  if (points_in_world.size() != pixels.size()) return Fail("pose: point counts differ");
  if (points_in_world.size() < 6) {
    return Fail("pose needs at least 6 points, got " + std::to_string(points_in_world.size()));
  }
  STATION_RETURN_IF_ERROR(core::CheckNonCoplanar(points_in_world));

  // Initial pose: SQPnP is globally optimal for the algebraic error and needs
  // no initial guess; OpenCV undistorts the pixels with K and dist first.
  std::vector<cv::Point3d> object;
  std::vector<cv::Point2d> image;
  for (size_t i = 0; i < pixels.size(); ++i) {
    object.emplace_back(points_in_world[i].x(), points_in_world[i].y(), points_in_world[i].z());
    image.emplace_back(pixels[i].x(), pixels[i].y());
  }
  cv::Mat K;
  cv::eigen2cv(intrinsics.K, K);
  const core::Distortion& d = intrinsics.distortion;
  const cv::Mat dist = (cv::Mat_<double>(1, 5) << d.k1, d.k2, d.p1, d.p2, d.k3);
  cv::Mat rvec, tvec;
  bool ok = false;
  try {
    ok = cv::solvePnP(object, image, K, dist, rvec, tvec, false, cv::SOLVEPNP_SQPNP);
  } catch (const cv::Exception& e) {
    return Fail(std::string("pose: solvePnP failed: ") + e.what());
  }
  if (!ok) return Fail("pose: solvePnP found no solution");

  PoseBlock pose{rvec.at<double>(0), rvec.at<double>(1), rvec.at<double>(2),
                 tvec.at<double>(0), tvec.at<double>(1), tvec.at<double>(2)};
  IntrinsicsBlock intr = ToBlock(intrinsics);
  std::vector<Eigen::Vector3d> points = points_in_world;

  ceres::Problem problem;
  for (size_t i = 0; i < pixels.size(); ++i) {
    auto* cost = new ceres::AutoDiffCostFunction<ReprojectionResidual, 2, 10, 6, 3>(
        new ReprojectionResidual(pixels[i]));
    problem.AddResidualBlock(cost, new ceres::HuberLoss(options.huber_px), intr.data(), pose.data(),
                             points[i].data());
    // The frame points are the reference (thesis Table 1): held fixed.
    problem.SetParameterBlockConstant(points[i].data());
  }
  problem.SetParameterBlockConstant(intr.data());
  const ceres::Solver::Options solver =
      CalibrationSolverOptions(ceres::DENSE_QR, options.max_iterations, 1e-12);
  ceres::Solver::Summary ceres_summary;
  ceres::Solve(solver, &problem, &ceres_summary);

  const core::RigidTransform camera_from_world = FromBlock(pose);
  if (summary) {
    const double n = static_cast<double>(pixels.size());
    // Ceres' cost is 1/2 sum rho(r^2); with the robust loss that is not
    // the plain RMS, so the final figure is recomputed below by the caller.
    summary->converged = ceres_summary.termination_type == ceres::CONVERGENCE;
    summary->iterations = static_cast<int>(ceres_summary.iterations.size());
    summary->initial_rms_px = std::sqrt(2.0 * ceres_summary.initial_cost / n);
    summary->final_rms_px = std::sqrt(2.0 * ceres_summary.final_cost / n);
    summary->message = ceres_summary.message;
  }
  if (!ceres_summary.IsSolutionUsable())
    return Fail("pose refinement failed: " + ceres_summary.message);
  for (const auto& p : points_in_world) {
    if ((camera_from_world * p).z() <= 0) return Fail("pose: a frame point lies behind the camera");
  }
  return camera_from_world;
}

namespace {

using IntrinsicsByName = std::map<std::string, const core::CameraIntrinsicsFile*>;

// Checks the frame (>= 6 non-coplanar points) and the cameras (each
// observed once; with intrinsics, one per observed camera, image sizes
// agreeing); returns the intrinsics by camera name (empty without).
Result<IntrinsicsByName> CheckFrameInputs(
    const core::PointSet& frame, const std::vector<core::PointObservations>& observations,
    const std::vector<core::CameraIntrinsicsFile>& intrinsics) {
  if (observations.empty()) return Fail("no camera observations given");
  if (frame.points.size() < 6) {
    return Fail("the calibration frame has " + std::to_string(frame.points.size()) +
                " points, at least 6 are needed");
  }
  std::vector<Eigen::Vector3d> all;
  for (const auto& [id, p] : frame.points) all.push_back(p);
  auto planar = core::CheckNonCoplanar(all);
  if (!planar.ok()) return Fail("calibration frame: " + planar.error().message);
  std::set<std::string> names;
  for (const auto& obs : observations) {
    if (!names.insert(obs.camera).second)
      return Fail("camera '" + obs.camera + "' is observed twice");
  }
  IntrinsicsByName by_name;
  if (intrinsics.empty()) return by_name;
  for (const auto& in : intrinsics) {
    if (!by_name.emplace(in.name, &in).second)
      return Fail("intrinsics for camera '" + in.name + "' given twice");
    if (!names.count(in.name))
      return Fail("intrinsics for camera '" + in.name + "' match no observation file");
  }
  for (const auto& obs : observations) {
    auto it = by_name.find(obs.camera);
    if (it == by_name.end())
      return Fail("camera '" + obs.camera + "' has observations but no intrinsics");
    const core::Intrinsics& in = it->second->intrinsics;
    if (in.width != obs.width || in.height != obs.height) {
      return Fail("camera '" + obs.camera + "': observations are " + std::to_string(obs.width) +
                  "x" + std::to_string(obs.height) + " but its intrinsics are " +
                  std::to_string(in.width) + "x" + std::to_string(in.height));
    }
  }
  return by_name;
}

// One camera from its observations of the frame: the thesis' DLT without
// `intrinsics`, else PnP + refinement. Appends the camera to
// `result.calibration` and its report to `result.cameras`.
core::Status CalibrateCamera(const core::PointSet& frame, const core::PointObservations& obs,
                             const core::CameraIntrinsicsFile* intrinsics,
                             const FrameCalibrationOptions& options,
                             FrameCalibrationResult& result) {
  auto ids = MatchedIds(frame, obs);
  if (!ids.ok()) return ids.error();
  std::vector<Eigen::Vector3d> points;
  std::vector<Eigen::Vector2d> pixels;
  for (int id : *ids) {
    points.push_back(frame.points.at(id));
    pixels.push_back(obs.points.at(id));
  }
  auto planar = core::CheckNonCoplanar(points);
  if (!planar.ok()) return Fail("camera '" + obs.camera + "': " + planar.error().message);

  FrameCameraReport report;
  report.name = obs.camera;
  report.points = static_cast<int>(ids->size());
  std::vector<double> residuals;
  if (!intrinsics) {
    // The thesis' method (4.5): linear DLT, no lens model.
    auto dlt = core::CalibrateDlt(points, pixels);
    if (!dlt.ok()) return Fail("camera '" + obs.camera + "': " + dlt.error().message);
    result.calibration.cameras.push_back(
        core::Camera::FromProjection(obs.camera, obs.width, obs.height, dlt->P, dlt->rms_px));
    residuals = dlt->residuals_px;
  } else {
    const core::Intrinsics& in = intrinsics->intrinsics;
    auto pose = EstimateCameraPose(in, points, pixels, options, &report.refinement);
    if (!pose.ok()) return Fail("camera '" + obs.camera + "': " + pose.error().message);
    core::Camera cam = core::Camera::FromModel(obs.camera, in, *pose);
    for (size_t i = 0; i < points.size(); ++i) {
      auto px = cam.Project(points[i]);
      residuals.push_back(px ? (*px - pixels[i]).norm() : 1e9);
    }
    cam.set_rms_px(Rms(residuals));
    result.calibration.cameras.push_back(cam);
  }
  for (size_t i = 0; i < ids->size(); ++i) report.residuals_px[(*ids)[i]] = residuals[i];
  report.rms_px = Rms(residuals);
  report.refinement.final_rms_px = report.rms_px;
  Report(options, "camera " + obs.camera + ": " + std::to_string(report.points) + " points, RMS " +
                      std::to_string(report.rms_px) + " px");
  result.cameras.push_back(std::move(report));
  return core::OkStatus();
}

// Reconstruction check (thesis 4.6): triangulate each frame point from
// every camera that saw it and compare with its measured position.
void CheckReconstruction(const core::PointSet& frame,
                         const std::vector<core::PointObservations>& observations,
                         FrameCalibrationResult& result) {
  std::vector<double> errors;
  for (const auto& [id, xyz] : frame.points) {
    std::vector<core::ViewObservation> views;
    for (size_t c = 0; c < observations.size(); ++c) {
      auto it = observations[c].points.find(id);
      if (it == observations[c].points.end()) continue;
      const core::Camera& cam = result.calibration.cameras[c];
      auto ideal = cam.Undistort(it->second);
      if (!ideal.ok()) continue;
      views.push_back({cam.ideal_projection(), *ideal});
    }
    if (views.size() < 2) continue;
    auto tri = core::Triangulate(views);
    if (!tri) continue;
    FramePointError e;
    e.id = id;
    e.views = static_cast<int>(views.size());
    e.error_mm = (tri->point_in_world - xyz).norm();
    errors.push_back(e.error_mm);
    result.reconstruction_max_mm = std::max(result.reconstruction_max_mm, e.error_mm);
    result.point_errors.push_back(e);
  }
  result.reconstruction_rms_mm = Rms(errors);
}

}  // namespace

Result<FrameCalibrationResult> CalibrateFromFrame(
    const core::PointSet& frame, const std::vector<core::PointObservations>& observations,
    const std::vector<core::CameraIntrinsicsFile>& intrinsics,
    const FrameCalibrationOptions& options) {
  STATION_RETURN_IF_ERROR(options.Validate());
  auto by_name = CheckFrameInputs(frame, observations, intrinsics);
  if (!by_name.ok()) return by_name.error();
  FrameCalibrationResult result;
  result.used_intrinsics = !intrinsics.empty();
  for (const auto& obs : observations) {
    const core::CameraIntrinsicsFile* in =
        result.used_intrinsics ? by_name->at(obs.camera) : nullptr;
    STATION_RETURN_IF_ERROR(CalibrateCamera(frame, obs, in, options, result));
  }
  CheckReconstruction(frame, observations, result);
  return result;
}

}  // namespace station::calib
