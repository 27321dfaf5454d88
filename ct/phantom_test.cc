// Tests of the hip phantom: tissue values where the anatomy says, and a
// DICOM round trip with its fiducial list.
#include "ct/phantom.h"

#include <gtest/gtest.h>

#include <fstream>

#include "ct/dicom_io.h"
#include "ct/test_util.h"

namespace station::ct {
namespace {

namespace fs = std::filesystem;

float HuAt(const Volume& volume, const Eigen::Vector3d& p) {
  const Eigen::Vector3d index = volume.IndexFromPatient() * p;
  return volume.At(static_cast<int>(std::lround(index.x())),
                   static_cast<int>(std::lround(index.y())),
                   static_cast<int>(std::lround(index.z())));
}

TEST(MakeHipPhantom, TissuesHaveRealisticHu) {
  PhantomOptions options;
  options.spacing_mm = Eigen::Vector3d(2, 2, 2);
  const Phantom phantom = MakeHipPhantom(options);
  const Volume& v = phantom.volume;
  EXPECT_EQ(v.dims(), Eigen::Vector3i(91, 81, 131));
  EXPECT_NEAR(HuAt(v, {0, 0, 0}), 300, 140);            // trabecular femoral head
  EXPECT_NEAR(HuAt(v, {-44.5, -9.8, -100}), 1400, 20);  // femoral shaft cortex
  EXPECT_NEAR(HuAt(v, {-32.5, -9.8, -100}), 30, 10);    // marrow canal
  EXPECT_NEAR(HuAt(v, {-80, 0, 0}), 45, 10);            // muscle
  EXPECT_NEAR(HuAt(v, {-100, -80, -150}), -1000, 1);    // air in the corner
  ASSERT_EQ(phantom.fiducials.size(), 6u);
  for (const Fiducial& f : phantom.fiducials) EXPECT_GT(HuAt(v, f.xyz_mm), 300) << f.id;
}

TEST(WritePhantom, DicomRoundTripAndFiducials) {
  PhantomOptions options;
  options.spacing_mm = Eigen::Vector3d(4, 4, 5);
  options.bead_radius_mm = 2;
  const Phantom phantom = MakeHipPhantom(options);
  testing::TempDir dir;
  ASSERT_TRUE(WritePhantom(phantom, dir.path()).ok());
  auto loaded = LoadDicomSeries(dir.path() / "dicom");
  ASSERT_TRUE(loaded.ok()) << loaded.error().message;
  EXPECT_EQ(loaded->dims(), phantom.volume.dims());
  EXPECT_TRUE(loaded->origin_mm().isApprox(phantom.volume.origin_mm()));
  EXPECT_TRUE(loaded->spacing_mm().isApprox(phantom.volume.spacing_mm(), 1e-6));
  for (std::size_t n = 0; n < loaded->hu().size(); n += 97) {
    ASSERT_NEAR(loaded->hu()[n], phantom.volume.hu()[n], 0.5 + 1e-3);
  }
  std::ifstream in(dir.path() / "fiducials.json");
  const nlohmann::json json = nlohmann::json::parse(in);
  ASSERT_EQ(json["points"].size(), 6u);
  EXPECT_EQ(json["points"][0]["id"], 1);
  EXPECT_DOUBLE_EQ(json["points"][0]["xyz"][2].get<double>(), phantom.fiducials[0].xyz_mm.z());
  std::ifstream targets_in(dir.path() / "targets.json");
  const nlohmann::json targets = nlohmann::json::parse(targets_in);
  ASSERT_EQ(targets["targets"].size(), phantom.targets.size());
  EXPECT_EQ(targets["targets"][0]["name"], "femoral head centre");
}

TEST(HipPhantom, TargetsLieOnTheBone) {
  PhantomOptions options;
  options.spacing_mm = Eigen::Vector3d(1, 1, 1);
  const Phantom phantom = MakeHipPhantom(options);
  ASSERT_EQ(phantom.targets.size(), 3u);
  auto hu_at = [&](const Eigen::Vector3d& p) {
    const Eigen::Vector3d index = phantom.volume.IndexFromPatient() * p;
    const Eigen::Vector3i n = phantom.volume.dims();
    const int i = static_cast<int>(std::lround(index.x())),
              j = static_cast<int>(std::lround(index.y())),
              k = static_cast<int>(std::lround(index.z()));
    return phantom.volume.hu()[(static_cast<std::size_t>(k) * n.y() + j) * n.x() + i];
  };
  // The head centre is trabecular bone; the surface targets are within 2 mm
  // of cortical bone (a voxel of >= 1000 HU within that distance).
  EXPECT_GT(hu_at(phantom.targets[0].xyz_mm), 150.0f);
  for (size_t t = 1; t < phantom.targets.size(); ++t) {
    float most = -1000;
    for (int dx = -2; dx <= 2; ++dx)
      for (int dy = -2; dy <= 2; ++dy)
        for (int dz = -2; dz <= 2; ++dz)
          most = std::max(most, hu_at(phantom.targets[t].xyz_mm + Eigen::Vector3d(dx, dy, dz)));
    EXPECT_GE(most, 1000.0f) << phantom.targets[t].name;
  }
}

TEST(PhantomOptions, ValidateRejectsBadSpacing) {
  PhantomOptions options;
  EXPECT_TRUE(options.Validate().ok());
  options.spacing_mm = Eigen::Vector3d(0, 1, 1);
  EXPECT_FALSE(options.Validate().ok());
  options.spacing_mm = Eigen::Vector3d(1, 1, 1);
  options.bead_radius_mm = 0;
  EXPECT_FALSE(options.Validate().ok());
}

}  // namespace
}  // namespace station::ct
