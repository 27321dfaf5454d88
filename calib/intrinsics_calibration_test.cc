// Tests of chessboard intrinsics: real data nobody here made (OpenCV's and
// MRPT's sample sets), a simulation, and rejected input.
#include "calib/intrinsics_calibration.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <random>

#include "tests/support/synthetic_rig.h"
#include "tests/support/temp_dir.h"

namespace station::calib {
namespace {

const char kOpenCvData[] = "/usr/share/doc/opencv-doc/examples/data";
const char kMrptData[] = "/usr/share/mrpt/datasets/stereo-calib";

std::vector<std::string> OpenCvLeftImages() {
  std::vector<std::string> paths;
  for (int i = 1; i <= 14; ++i) {
    const std::string p =
        std::string(kOpenCvData) + "/left" + (i < 10 ? "0" : "") + std::to_string(i) + ".jpg";
    if (std::filesystem::exists(p)) paths.push_back(p);
  }
  return paths;
}

// OpenCV's left01..left14 (left10 is not shipped): the reference
// left_intrinsics.yml beside them says fx = fy = 535.9, cx = 342.3,
// cy = 235.6, RMS 0.393 px (made with CALIB_FIX_ASPECT_RATIO).
TEST(CalibrateIntrinsics, MatchesOpenCvReferenceOnItsSampleImages) {
  const auto paths = OpenCvLeftImages();
  if (paths.size() < 10)
    GTEST_SKIP() << "opencv-doc sample images not installed (" << kOpenCvData << ")";
  ChessboardOptions options;
  options.cols = 9;
  options.rows = 6;
  options.square_mm = 25.0;
  options.fix_aspect_ratio = true;
  auto result = CalibrateIntrinsicsFromImages(paths, "left", options);
  ASSERT_TRUE(result.ok()) << result.error().message;
  const Eigen::Matrix3d& K = result->camera.intrinsics.K;
  EXPECT_NEAR(K(0, 0), 535.9, 2.0);
  EXPECT_NEAR(K(1, 1), 535.9, 2.0);
  EXPECT_NEAR(K(0, 2), 342.3, 2.0);
  EXPECT_NEAR(K(1, 2), 235.6, 2.0);
  EXPECT_NEAR(result->rms_px, 0.393, 0.05);
  EXPECT_NEAR(result->camera.intrinsics.distortion.k1, -0.266, 0.02);
  EXPECT_EQ(result->camera.intrinsics.width, 640);
  ASSERT_EQ(result->images.size(), paths.size());
  int used = 0;
  for (const auto& im : result->images) {
    if (!im.used) continue;
    ++used;
    EXPECT_GT(im.rms_px, 0.0) << im.source;
    EXPECT_LT(im.rms_px, 1.5) << im.source;
  }
  EXPECT_GE(used, 12);
}

// MRPT's Bumblebee2 pairs (9x6 inner corners, 34 mm squares): each side's
// intrinsics from its own images, then the relative pose with them fixed.
// The Bumblebee2's baseline is 120 mm (MRPT's reference: 119.4 mm).
TEST(CalibrateStereoFixedIntrinsics, MrptBumblebeeBaseline) {
  std::vector<std::string> left, right;
  for (int i = 0; i < 20; ++i) {
    const std::string l = std::string(kMrptData) + "/" + std::to_string(i) + "_left.jpg";
    const std::string r = std::string(kMrptData) + "/" + std::to_string(i) + "_right.jpg";
    if (std::filesystem::exists(l) && std::filesystem::exists(r)) {
      left.push_back(l);
      right.push_back(r);
    }
  }
  if (left.size() < 3)
    GTEST_SKIP() << "mrpt-common stereo-calib images not installed (" << kMrptData << ")";
  ChessboardOptions options;
  options.cols = 9;
  options.rows = 6;
  options.square_mm = 34.0;
  // Four views cannot pin a sixth-order radial term down.
  options.estimate_k3 = false;
  auto l = CalibrateIntrinsicsFromImages(left, "left", options);
  ASSERT_TRUE(l.ok()) << l.error().message;
  auto r = CalibrateIntrinsicsFromImages(right, "right", options);
  ASSERT_TRUE(r.ok()) << r.error().message;
  // Pairs in which both sides found the board.
  std::vector<BoardView> lv, rv;
  for (const auto& a : l->views) {
    for (const auto& b : r->views) {
      if (a.source.substr(0, a.source.find("_left")) ==
          b.source.substr(0, b.source.find("_right"))) {
        lv.push_back(a);
        rv.push_back(b);
      }
    }
  }
  ASSERT_GE(lv.size(), 3u);
  auto stereo =
      CalibrateStereoFixedIntrinsics(lv, rv, l->camera.intrinsics, r->camera.intrinsics, options);
  ASSERT_TRUE(stereo.ok()) << stereo.error().message;
  EXPECT_NEAR(stereo->baseline_mm, 119.4, 5.0);
  EXPECT_LT(stereo->rms_px, 1.0);
}

// Corners projected through a known Pi-camera-like model with 0.1 px noise:
// calibrateCamera gets K within a few pixels and k1 within a few per cent.
TEST(CalibrateIntrinsics, RecoversSimulatedCamera) {
  const core::Intrinsics truth = testing::CalibRigIntrinsics();
  ChessboardOptions options;
  options.square_mm = 30.0;
  std::mt19937 rng(5);
  std::normal_distribution<double> noise(0.0, 0.1);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<BoardView> views;
  const Eigen::Vector3d board_centre(4 * 30.0, 2.5 * 30.0, 0);
  for (int v = 0; v < 15; ++v) {
    // Board 400-700 mm away, tilted up to ~40 deg, anywhere in the image.
    const Eigen::Vector3d eye(u(rng) * 250, u(rng) * 150, -(550 + u(rng) * 150));
    const Eigen::Vector3d target(u(rng) * 40, u(rng) * 40, 0);
    core::RigidTransform camera_from_board =
        testing::LookAt(eye + board_centre, target + board_centre, Eigen::Vector3d(0, -1, 0));
    BoardView view;
    view.source = "sim" + std::to_string(v);
    bool inside = true;
    for (const auto& p : options.BoardPoints()) {
      auto px = truth.ProjectFromCamera(camera_from_board * p);
      if (!px || px->x() < 0 || px->y() < 0 || px->x() > 1919 || px->y() > 1079) inside = false;
      if (px) view.corners_px.push_back(*px + Eigen::Vector2d(noise(rng), noise(rng)));
    }
    if (inside) views.push_back(view);
  }
  ASSERT_GE(views.size(), 8u);
  auto result = CalibrateIntrinsicsFromViews(views, 1920, 1080, "sim", options);
  ASSERT_TRUE(result.ok()) << result.error().message;
  const Eigen::Matrix3d& K = result->camera.intrinsics.K;
  EXPECT_NEAR(K(0, 0), truth.K(0, 0), 5.0);
  EXPECT_NEAR(K(1, 1), truth.K(1, 1), 5.0);
  EXPECT_NEAR(K(0, 2), truth.K(0, 2), 5.0);
  EXPECT_NEAR(K(1, 2), truth.K(1, 2), 5.0);
  EXPECT_NEAR(result->camera.intrinsics.distortion.k1, truth.distortion.k1, 0.02);
  EXPECT_LT(result->rms_px, 0.2);
}

TEST(CalibrateIntrinsics, WrongBoardSizeIsAClearError) {
  const auto paths = OpenCvLeftImages();
  if (paths.size() < 3)
    GTEST_SKIP() << "opencv-doc sample images not installed (" << kOpenCvData << ")";
  ChessboardOptions options;
  options.cols = 7;
  options.rows = 5;
  const std::vector<std::string> some(paths.begin(), paths.begin() + 3);
  auto result = CalibrateIntrinsicsFromImages(some, "left", options);
  ASSERT_FALSE(result.ok());
  EXPECT_NE(result.error().message.find("no 7x5 board found in any of 3 images"), std::string::npos)
      << result.error().message;
}

TEST(DetectChessboard, RejectsBlurredBoardAndSaysWhy) {
  const auto paths = OpenCvLeftImages();
  if (paths.empty())
    GTEST_SKIP() << "opencv-doc sample images not installed (" << kOpenCvData << ")";
  const auto dir = testing::MakeTempDir("blur");
  cv::Mat img = cv::imread(paths[0], cv::IMREAD_GRAYSCALE);
  cv::Mat blurred;
  cv::GaussianBlur(img, blurred, cv::Size(0, 0), 3.0);
  const std::string path = (dir / "blurred.png").string();
  cv::imwrite(path, blurred);
  ChessboardOptions options;
  ImageReport report;
  int w = 0, h = 0;
  auto sharp = DetectChessboard(paths[0], options, &w, &h, &report);
  ASSERT_TRUE(sharp.ok()) << sharp.error().message;
  EXPECT_EQ(sharp->corners_px.size(), 54u);
  auto view = DetectChessboard(path, options, &w, &h, &report);
  EXPECT_FALSE(view.ok());
  EXPECT_FALSE(report.used);
  // Gaussian sigma 3 px widens the 10-90% edge rise to ~8 px.
  EXPECT_NE(report.reason.find("blurred (edge width"), std::string::npos) << report.reason;
  EXPECT_NE(view.error().message.find("blurred.png: blurred"), std::string::npos)
      << view.error().message;
  std::filesystem::remove_all(dir);
}

TEST(ChessboardOptions, Validate) {
  ChessboardOptions o;
  EXPECT_TRUE(o.Validate().ok());
  o.cols = 6;
  EXPECT_FALSE(o.Validate().ok());  // 6x6 is ambiguous
  o = {};
  o.square_mm = 0;
  EXPECT_FALSE(o.Validate().ok());
  EXPECT_EQ(ChessboardOptions{}.BoardPoints().size(), 54u);
}

}  // namespace
}  // namespace station::calib
