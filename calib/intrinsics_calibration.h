// Camera intrinsics from chessboard images (`calib intrinsics`): corner
// detection with sub-pixel refinement, blur rejection, Zhang's calibration
// (cv::calibrateCamera), and a fixed-intrinsics stereo fit for validation.
#pragma once

#include <Eigen/Core>
#include <functional>
#include <string>
#include <vector>

#include "core/files.h"
#include "core/result.h"
#include "core/rigid_transform.h"

namespace station::calib {

struct ChessboardOptions {
  int cols = 9;  // inner corners per row
  int rows = 6;  // inner corners per column
  double square_mm = 25.0;
  // Boards whose edges are wider than this (cv::estimateChessboardSharpness,
  // average 10-90% edge rise in pixels) are rejected as blurred.
  double max_edge_width_px = 5.0;
  int min_images = 3;
  // Largest cornerSubPix half-window (px); smaller when the squares are small.
  int corner_half_window_px = 11;
  // Fix fx/fy to the initial ratio (OpenCV CALIB_FIX_ASPECT_RATIO), as the
  // reference left_intrinsics.yml of OpenCV's sample was made.
  bool fix_aspect_ratio = false;
  // Estimate k3 (cheap lenses with strong barrel distortion need it; with few
  // views it can be unstable).
  bool estimate_k3 = true;
  std::function<void(const std::string&)> progress;

  core::Status Validate() const;
  // The board's inner corners in board coordinates (mm, z = 0), row by row.
  std::vector<Eigen::Vector3d> BoardPoints() const;
};

// One image's chessboard corners (raw pixels, row by row as BoardPoints()).
struct BoardView {
  std::string source;  // file name, or a label
  std::vector<Eigen::Vector2d> corners_px;
};

struct ImageReport {
  std::string source;
  bool used = false;
  std::string reason;        // why it was rejected; empty when used
  double edge_width_px = 0;  // sharpness; 0 when no board was found
  double rms_px = 0;         // per-view reprojection RMS after calibration
};

struct IntrinsicsCalibrationResult {
  core::CameraIntrinsicsFile camera;                    // name, K, dist, rms_px
  std::vector<ImageReport> images;                      // every input image, input order
  std::vector<BoardView> views;                         // the views used
  std::vector<core::RigidTransform> camera_from_board;  // per used view
  double rms_px = 0;
};

// Finds the board in a grey image file. Error says why not (unreadable, no
// board of that size, blurred); `report` gets the details either way.
core::Result<BoardView> DetectChessboard(const std::string& path, const ChessboardOptions& options,
                                         int* width, int* height, ImageReport* report);

// Calibrates from image files (all the same size). Rejected images are
// listed in the result; an error if fewer than options.min_images remain.
core::Result<IntrinsicsCalibrationResult> CalibrateIntrinsicsFromImages(
    const std::vector<std::string>& paths, const std::string& camera_name,
    const ChessboardOptions& options);

// Calibrates from already detected corners (e.g. a simulation).
core::Result<IntrinsicsCalibrationResult> CalibrateIntrinsicsFromViews(
    const std::vector<BoardView>& views, int width, int height, const std::string& camera_name,
    const ChessboardOptions& options);

struct StereoResult {
  core::RigidTransform right_from_left;
  double baseline_mm = 0;
  double rms_px = 0;
};

// Relative pose of two cameras with fixed intrinsics from simultaneous views
// of the same board (cv::stereoCalibrate with CALIB_FIX_INTRINSIC).
core::Result<StereoResult> CalibrateStereoFixedIntrinsics(const std::vector<BoardView>& left,
                                                          const std::vector<BoardView>& right,
                                                          const core::Intrinsics& left_intrinsics,
                                                          const core::Intrinsics& right_intrinsics,
                                                          const ChessboardOptions& options);

// Expands a glob pattern ('DIR/*.png'), sorted; empty when nothing matches.
std::vector<std::string> ExpandGlob(const std::string& pattern);

}  // namespace station::calib
