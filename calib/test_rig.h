// Test-only synthetic rig for the calib tests: Pi-camera-V2-like cameras
// around the thesis calibration frame and a 50 cm workspace, with seeded
// pixel noise. The frame and the noisy observations are the cross-module
// tests/support/synthetic_rig's; the rig geometry (1 m, cam0.., a 60 deg
// pair) and the wand recording stay the calib tests' own.
#pragma once

#include <Eigen/Core>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "core/camera.h"
#include "core/files.h"
#include "core/protocol.h"

namespace station::calib::testing {

// 1920x1080, fx ~ 1400 px, with radial + tangential distortion of the size
// a Raspberry Pi Camera V2 shows at 1080p.
core::Intrinsics PiCameraV2Intrinsics();

// camera_from_world for a camera at `centre` looking at `target` (world y is
// roughly "up" in the image: the thesis frame's y points towards the cameras).
core::RigidTransform LookAt(const Eigen::Vector3d& centre, const Eigen::Vector3d& target,
                            const Eigen::Vector3d& up = Eigen::Vector3d(0, 0, 1));

// Centre of the 50 cm workspace, around the thesis frame.
Eigen::Vector3d WorkspaceCentre();

// `n` cameras on an arc at `distance_mm` from the workspace centre, looking
// at it, named cam0, cam1, ... (n = 2 gives a left/right pair ~60 deg apart).
std::vector<core::Camera> MakeRig(int n, double distance_mm = 1000.0,
                                  const core::Intrinsics& intrinsics = PiCameraV2Intrinsics());

// The thesis calibration frame (Table 1, 12 points, mm):
// station::testing::ThesisFrame().
core::PointSet ThesisFrame();

// Raw pixels of the points as `camera` sees them, with Gaussian noise of
// sigma `noise_px` per axis (station::testing::ObservePoints), as a
// camera's observations file.
core::PointObservations Observe(const core::Camera& camera, const core::PointSet& points,
                                double noise_px, std::mt19937& rng);

// A recording of a two-marker wand (ids 1 and 2, `wand_mm` apart) waved
// through the workspace at 30 fps, camera c capturing 4c ms after camera 0,
// raw pixels with `noise_px` noise. `planar` keeps it in one horizontal
// plane (degenerate motion); only the first `visible_cameras` cameras (all
// when < 0) see it.
std::vector<core::FrameMessage> WandRecording(const std::vector<core::Camera>& rig, double wand_mm,
                                              int instants, double noise_px, unsigned seed,
                                              bool planar = false, int visible_cameras = -1);

// A fresh empty folder under the system temp folder (removed by the caller).
std::filesystem::path MakeTempDir(const std::string& prefix);

}  // namespace station::calib::testing
