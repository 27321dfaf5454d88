// Chessboard intrinsics (Zhang 2000, via OpenCV) with per-image quality checks.
#include "calib/intrinsics_calibration.h"

#include <glob.h>

#include <algorithm>
#include <cmath>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace station::calib {
namespace {

using core::Fail;
using core::Result;

std::vector<cv::Point3f> BoardObject(const ChessboardOptions& o) {
  std::vector<cv::Point3f> obj;
  for (const auto& p : o.BoardPoints()) {
    obj.emplace_back(static_cast<float>(p.x()), static_cast<float>(p.y()),
                     static_cast<float>(p.z()));
  }
  return obj;
}

std::vector<cv::Point2f> ToCv(const std::vector<Eigen::Vector2d>& px) {
  std::vector<cv::Point2f> out;
  for (const auto& p : px) out.emplace_back(static_cast<float>(p.x()), static_cast<float>(p.y()));
  return out;
}

cv::Mat DistortionMat(const core::Distortion& d) {
  return (cv::Mat_<double>(1, 5) << d.k1, d.k2, d.p1, d.p2, d.k3);
}

void Progress(const ChessboardOptions& o, const std::string& line) {
  if (o.progress) o.progress(line);
}

}  // namespace

core::Status ChessboardOptions::Validate() const {
  if (cols < 2 || rows < 2) return Fail("the board needs at least 2x2 inner corners");
  if (cols == rows) {
    // A square board's corner order is ambiguous under a 90-degree turn.
    return Fail(
        "a board with as many inner corners per row as per column is ambiguous; use e.g. 9x6");
  }
  if (!(square_mm > 0)) return Fail("square size must be > 0 mm");
  if (!(max_edge_width_px > 0)) return Fail("max_edge_width_px must be > 0");
  if (min_images < 1) return Fail("min_images must be >= 1");
  if (corner_half_window_px < 2) return Fail("corner_half_window_px must be >= 2");
  return core::OkStatus();
}

std::vector<Eigen::Vector3d> ChessboardOptions::BoardPoints() const {
  std::vector<Eigen::Vector3d> pts;
  for (int r = 0; r < rows; ++r) {
    for (int c = 0; c < cols; ++c) pts.emplace_back(c * square_mm, r * square_mm, 0.0);
  }
  return pts;
}

Result<BoardView> DetectChessboard(const std::string& path, const ChessboardOptions& options,
                                   int* width, int* height, ImageReport* report) {
  ImageReport local;
  ImageReport& rep = report ? *report : local;
  rep = ImageReport{};
  rep.source = path;
  const cv::Mat gray = cv::imread(path, cv::IMREAD_GRAYSCALE);
  if (gray.empty()) {
    rep.reason = "cannot read the image";
    return Fail(path + ": cannot read the image");
  }
  if (width) *width = gray.cols;
  if (height) *height = gray.rows;
  const cv::Size pattern(options.cols, options.rows);
  std::vector<cv::Point2f> corners;
  const bool found = cv::findChessboardCorners(
      gray, pattern, corners,
      cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE | cv::CALIB_CB_FAST_CHECK);
  if (!found) {
    rep.reason =
        "no " + std::to_string(options.cols) + "x" + std::to_string(options.rows) + " board found";
    return Fail(path + ": " + rep.reason);
  }
  // Sub-pixel refinement on the gradient orthogonality condition (OpenCV
  // cornerSubPix; Förstner & Gülch 1987). OpenCV's calibration sample uses
  // an 11 px half-window (its reference left_intrinsics.yml was made so);
  // the window must not reach the neighbouring corner or it may lock onto it.
  double min_spacing_px = 1e9;
  for (int r = 0; r < options.rows; ++r) {
    for (int c = 0; c + 1 < options.cols; ++c) {
      const size_t i = static_cast<size_t>(r * options.cols + c);
      min_spacing_px =
          std::min(min_spacing_px, static_cast<double>(cv::norm(corners[i + 1] - corners[i])));
    }
  }
  const int half_window = std::clamp(static_cast<int>(std::floor(min_spacing_px)) - 2, 2,
                                     options.corner_half_window_px);
  cv::cornerSubPix(gray, corners, cv::Size(half_window, half_window), cv::Size(-1, -1),
                   cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 50, 1e-3));
  const cv::Scalar sharpness = cv::estimateChessboardSharpness(gray, pattern, corners);
  rep.edge_width_px = sharpness[0];
  if (!(sharpness[0] <= options.max_edge_width_px)) {
    rep.reason = "blurred (edge width " + std::to_string(sharpness[0]) + " px > " +
                 std::to_string(options.max_edge_width_px) + ")";
    return Fail(path + ": " + rep.reason);
  }
  BoardView view;
  view.source = path;
  for (const auto& c : corners) view.corners_px.emplace_back(c.x, c.y);
  rep.used = true;
  return view;
}

Result<IntrinsicsCalibrationResult> CalibrateIntrinsicsFromViews(
    const std::vector<BoardView>& views, int width, int height, const std::string& camera_name,
    const ChessboardOptions& options) {
  STATION_RETURN_IF_ERROR(options.Validate());
  if (static_cast<int>(views.size()) < options.min_images) {
    return Fail(std::to_string(views.size()) + " usable board views, at least " +
                std::to_string(options.min_images) + " are needed");
  }
  const size_t n_corners = static_cast<size_t>(options.cols * options.rows);
  std::vector<std::vector<cv::Point3f>> object;
  std::vector<std::vector<cv::Point2f>> image;
  for (const auto& v : views) {
    if (v.corners_px.size() != n_corners) return Fail(v.source + ": wrong number of corners");
    object.push_back(BoardObject(options));
    image.push_back(ToCv(v.corners_px));
  }
  cv::Mat K = cv::Mat::eye(3, 3, CV_64F);
  cv::Mat dist = cv::Mat::zeros(1, 5, CV_64F);
  std::vector<cv::Mat> rvecs, tvecs;
  cv::Mat std_intr, std_extr, per_view;
  int flags = 0;
  if (options.fix_aspect_ratio) flags |= cv::CALIB_FIX_ASPECT_RATIO;
  if (!options.estimate_k3) flags |= cv::CALIB_FIX_K3;
  double rms = 0;
  try {
    rms = cv::calibrateCamera(
        object, image, cv::Size(width, height), K, dist, rvecs, tvecs, std_intr, std_extr, per_view,
        flags, cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 100, 1e-12));
  } catch (const cv::Exception& e) {
    return Fail(std::string("calibrateCamera failed: ") + e.what());
  }
  if (!std::isfinite(rms) || K.at<double>(0, 0) <= 0 || K.at<double>(1, 1) <= 0) {
    return Fail("calibration diverged (board views too similar?)");
  }

  IntrinsicsCalibrationResult out;
  out.rms_px = rms;
  out.camera.name = camera_name;
  out.camera.rms_px = rms;
  out.camera.intrinsics.width = width;
  out.camera.intrinsics.height = height;
  Eigen::Matrix3d Ke;
  cv::cv2eigen(K, Ke);
  Ke(0, 1) = 0.0;
  out.camera.intrinsics.K = Ke;
  out.camera.intrinsics.distortion = {dist.at<double>(0), dist.at<double>(1), dist.at<double>(2),
                                      dist.at<double>(3), dist.at<double>(4)};
  out.views = views;
  for (size_t i = 0; i < views.size(); ++i) {
    ImageReport rep;
    rep.source = views[i].source;
    rep.used = true;
    rep.rms_px = per_view.at<double>(static_cast<int>(i));
    out.images.push_back(rep);
    cv::Mat R;
    cv::Rodrigues(rvecs[i], R);
    core::RigidTransform t;
    cv::cv2eigen(R, t.rotation);
    t.translation =
        Eigen::Vector3d(tvecs[i].at<double>(0), tvecs[i].at<double>(1), tvecs[i].at<double>(2));
    out.camera_from_board.push_back(t);
  }
  return out;
}

Result<IntrinsicsCalibrationResult> CalibrateIntrinsicsFromImages(
    const std::vector<std::string>& paths, const std::string& camera_name,
    const ChessboardOptions& options) {
  STATION_RETURN_IF_ERROR(options.Validate());
  if (paths.empty()) return Fail("no images given");
  std::vector<BoardView> views;
  std::vector<ImageReport> reports;
  int width = 0, height = 0;
  for (size_t i = 0; i < paths.size(); ++i) {
    int w = 0, h = 0;
    ImageReport rep;
    auto view = DetectChessboard(paths[i], options, &w, &h, &rep);
    if (view.ok()) {
      if (views.empty()) {
        width = w;
        height = h;
      } else if (w != width || h != height) {
        return Fail(paths[i] + ": image is " + std::to_string(w) + "x" + std::to_string(h) +
                    ", the others " + std::to_string(width) + "x" + std::to_string(height));
      }
      views.push_back(std::move(*view));
    }
    Progress(options,
             "[" + std::to_string(i + 1) + "/" + std::to_string(paths.size()) + "] " + paths[i] +
                 ": " +
                 (rep.used ? "board found, edge width " + std::to_string(rep.edge_width_px) + " px"
                           : "rejected: " + rep.reason));
    reports.push_back(rep);
  }
  if (views.empty()) {
    return Fail("no " + std::to_string(options.cols) + "x" + std::to_string(options.rows) +
                " board found in any of " + std::to_string(paths.size()) +
                " images (wrong --board size?)");
  }
  Progress(options, "calibrating from " + std::to_string(views.size()) + " views");
  auto result = CalibrateIntrinsicsFromViews(views, width, height, camera_name, options);
  if (!result.ok()) return result.error();
  // Merge: every input image with its fate, used ones with their RMS.
  size_t used = 0;
  for (auto& rep : reports) {
    if (rep.used) rep.rms_px = result->images[used++].rms_px;
  }
  result->images = reports;
  return result;
}

Result<StereoResult> CalibrateStereoFixedIntrinsics(const std::vector<BoardView>& left,
                                                    const std::vector<BoardView>& right,
                                                    const core::Intrinsics& left_intrinsics,
                                                    const core::Intrinsics& right_intrinsics,
                                                    const ChessboardOptions& options) {
  STATION_RETURN_IF_ERROR(options.Validate());
  if (left.size() != right.size() || left.empty())
    return Fail("stereo: need the same number (> 0) of views per side");
  std::vector<std::vector<cv::Point3f>> object;
  std::vector<std::vector<cv::Point2f>> image_l, image_r;
  for (size_t i = 0; i < left.size(); ++i) {
    object.push_back(BoardObject(options));
    image_l.push_back(ToCv(left[i].corners_px));
    image_r.push_back(ToCv(right[i].corners_px));
  }
  cv::Mat K1, K2, R, T, E, F;
  cv::eigen2cv(left_intrinsics.K, K1);
  cv::eigen2cv(right_intrinsics.K, K2);
  cv::Mat d1 = DistortionMat(left_intrinsics.distortion),
          d2 = DistortionMat(right_intrinsics.distortion);
  double rms = 0;
  try {
    rms = cv::stereoCalibrate(object, image_l, image_r, K1, d1, K2, d2,
                              cv::Size(left_intrinsics.width, left_intrinsics.height), R, T, E, F,
                              cv::CALIB_FIX_INTRINSIC);
  } catch (const cv::Exception& e) {
    return Fail(std::string("stereoCalibrate failed: ") + e.what());
  }
  StereoResult out;
  cv::cv2eigen(R, out.right_from_left.rotation);
  out.right_from_left.translation =
      Eigen::Vector3d(T.at<double>(0), T.at<double>(1), T.at<double>(2));
  out.baseline_mm = out.right_from_left.translation.norm();
  out.rms_px = rms;
  return out;
}

std::vector<std::string> ExpandGlob(const std::string& pattern) {
  std::vector<std::string> out;
  glob_t g{};
  if (::glob(pattern.c_str(), 0, nullptr, &g) == 0) {
    for (size_t i = 0; i < g.gl_pathc; ++i) out.emplace_back(g.gl_pathv[i]);
  }
  ::globfree(&g);
  std::sort(out.begin(), out.end());
  return out;
}

}  // namespace station::calib
