// Tests of the volume file readers (NIfTI, NRRD, MetaImage, InVesalius) and
// LoadVolume's dispatch and errors.
#include "ct/volume_io.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <zlib.h>

#include <cstring>
#include <fstream>
#include <iterator>

#include "ct/test_util.h"

namespace station::ct {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using testing::TempDir;

Volume SmallVolume() {
  const Eigen::Vector3i dims(5, 4, 3);
  std::vector<float> hu(60);
  for (int n = 0; n < 60; ++n) hu[static_cast<std::size_t>(n)] = static_cast<float>(n * 17 - 500);
  const Eigen::Matrix3d direction =
      Eigen::AngleAxisd(0.3, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  return Volume(dims, Eigen::Vector3d(0.5, 0.75, 2.0), direction, Eigen::Vector3d(10, -20, 30),
                std::move(hu), "test");
}

TEST(LoadNifti, RealPelvisCtHasExpectedGeometry) {
  auto volume = LoadVolume(testing::PelvisCtPath());
  ASSERT_TRUE(volume.ok()) << volume.error().message;
  EXPECT_EQ(volume->dims(), Eigen::Vector3i(122, 101, 112));
  EXPECT_TRUE(volume->spacing_mm().isApprox(Eigen::Vector3d(3, 3, 3), 1e-6));
  // RAS file axes seen from LPS: +i is patient right, +j anterior.
  EXPECT_EQ(volume->OrientationCode(), "RAS");
  const auto [lo, hi] = volume->HuRange();
  EXPECT_FLOAT_EQ(lo, -1207.0f);
  EXPECT_FLOAT_EQ(hi, 3382.0f);
  // SOURCE.md: world x spans -178..185 mm in RAS, i.e. LPS x = +178 at i = 0.
  EXPECT_NEAR(volume->origin_mm().x(), 177.96, 0.05);
  // The hip replacement (metal, >= 2000 HU) is on the patient's left (+x LPS).
  const Eigen::Affine3d patient_from_index = volume->PatientFromIndex();
  double metal_x = 0;
  int metal = 0;
  for (int k = 0; k < 112; ++k) {
    for (int j = 0; j < 101; ++j) {
      for (int i = 0; i < 122; ++i) {
        if (volume->At(i, j, k) >= 2000) {
          metal_x += (patient_from_index * Eigen::Vector3d(i, j, k)).x();
          ++metal;
        }
      }
    }
  }
  ASSERT_GT(metal, 100);
  EXPECT_GT(metal_x / metal, volume->CentreMm().x() + 40);
}

TEST(LoadNifti, TruncatedOrGarbageFilesAreClearErrors) {
  TempDir dir;
  const fs::path truncated = dir.path() / "cut.nii.gz";
  {
    std::ifstream in(testing::PelvisCtPath(), std::ios::binary);
    std::string bytes(20000, '\0');
    in.read(bytes.data(), 20000);
    std::ofstream(truncated, std::ios::binary) << bytes;
  }
  auto cut = LoadVolume(truncated);
  ASSERT_FALSE(cut.ok());
  EXPECT_THAT(cut.error().message, HasSubstr("cut.nii.gz"));
  const fs::path garbage = dir.path() / "junk.nii";
  std::ofstream(garbage) << "hello";
  auto junk = LoadVolume(garbage);
  ASSERT_FALSE(junk.ok());
  EXPECT_THAT(junk.error().message, HasSubstr("junk.nii"));
}

// Found by volume_nii_fuzzer (fuzz/corpus/volume_nii/oom-header-claims-
// gigabytes.nii): niftilib allocated what a short file's header claimed.
// The fuzzer's 4x3x2 seed loads; the same header claiming 4000x4000x100
// voxels is refused as truncated, before any allocation.
TEST(LoadNifti, HeaderClaimingMoreThanTheFileHoldsIsAnError) {
  std::ifstream in("fuzz/corpus/volume_nii/small.nii", std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  ASSERT_EQ(bytes.size(), 400u);
  TempDir dir;
  const fs::path seed = dir.path() / "small.nii", big = dir.path() / "big.nii";
  std::ofstream(seed, std::ios::binary) << bytes;
  auto small = LoadVolume(seed);
  ASSERT_TRUE(small.ok()) << small.error().message;
  EXPECT_EQ(small->dims(), Eigen::Vector3i(4, 3, 2));
  const std::int16_t dims[3] = {4000, 4000, 100};
  std::memcpy(bytes.data() + 42, dims, sizeof dims);  // dim[1..3] (nifti1.h)
  std::ofstream(big, std::ios::binary) << bytes;
  auto claimed = LoadVolume(big);
  ASSERT_FALSE(claimed.ok());
  EXPECT_THAT(claimed.error().message, HasSubstr("truncated voxel data"));
}

// Found by volume_nii_fuzzer (fuzz/corpus/volume_nii/crash-parallel-axes.nii):
// an sform with two parallel axes gave Volume a singular direction,
// and its precondition threw instead of the loader returning an error.
TEST(LoadNifti, ParallelSformAxesAreAnError) {
  std::ifstream in("fuzz/corpus/volume_nii/small.nii", std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  ASSERT_EQ(bytes.size(), 400u);
  const float srow[12] = {1, 1, 0, 0, 1, 1, 0, 0, 0, 0, 2, 0};  // srow_x, _y, _z
  std::memcpy(bytes.data() + 280, srow, sizeof srow);
  TempDir dir;
  const fs::path path = dir.path() / "parallel.nii";
  std::ofstream(path, std::ios::binary) << bytes;
  auto volume = LoadVolume(path);
  ASSERT_FALSE(volume.ok());
  EXPECT_THAT(volume.error().message, HasSubstr("degenerate"));
}

TEST(MetaImage, RoundTripKeepsGeometryAndValues) {
  TempDir dir;
  const Volume original = SmallVolume();
  const fs::path path = dir.path() / "v.mha";
  ASSERT_TRUE(WriteMetaImage(original, path).ok());
  auto loaded = LoadVolume(path);
  ASSERT_TRUE(loaded.ok()) << loaded.error().message;
  EXPECT_EQ(loaded->dims(), original.dims());
  EXPECT_TRUE(loaded->spacing_mm().isApprox(original.spacing_mm()));
  EXPECT_TRUE(loaded->direction().isApprox(original.direction(), 1e-12));
  EXPECT_TRUE(loaded->origin_mm().isApprox(original.origin_mm()));
  EXPECT_EQ(loaded->hu(), original.hu());
}

TEST(MetaImage, CompressedDataIsInflated) {
  TempDir dir;
  std::vector<std::int16_t> raw = {1, -2, 3, -4, 5, -6, 7, -8};
  std::string packed(compressBound(16), '\0');
  uLongf packed_size = static_cast<uLongf>(packed.size());
  ASSERT_EQ(compress(reinterpret_cast<Bytef*>(packed.data()), &packed_size,
                     reinterpret_cast<const Bytef*>(raw.data()), 16),
            Z_OK);
  packed.resize(packed_size);
  const fs::path path = dir.path() / "z.mha";
  std::ofstream(path, std::ios::binary)
      << "NDims = 3\nDimSize = 2 2 2\nElementSpacing = 1 1 1\nElementType = MET_SHORT\n"
         "CompressedData = True\nElementDataFile = LOCAL\n"
      << packed;
  auto volume = LoadVolume(path);
  ASSERT_TRUE(volume.ok()) << volume.error().message;
  EXPECT_FLOAT_EQ(volume->At(1, 1, 1), -8.0f);
}

TEST(MetaImage, TruncatedDataIsAnError) {
  TempDir dir;
  const fs::path path = dir.path() / "short.mha";
  ASSERT_TRUE(WriteMetaImage(SmallVolume(), path).ok());
  fs::resize_file(path, fs::file_size(path) - 10);
  auto volume = LoadVolume(path);
  ASSERT_FALSE(volume.ok());
  EXPECT_THAT(volume.error().message, HasSubstr("truncated"));
}

// Found by volume_mha_fuzzer (fuzz/corpus/volume_mha/crash-empty-data-file):
// an empty ElementDataFile named the folder, and reading it threw.
TEST(MetaImage, ElementDataFileThatIsNoFileIsAnError) {
  TempDir dir;
  const fs::path path = dir.path() / "v.mhd";
  std::ofstream(path) << "NDims = 3\nDimSize = 2 2 2\nElementType = MET_SHORT\nElementDataFile =\n";
  auto volume = LoadVolume(path);
  ASSERT_FALSE(volume.ok());
  EXPECT_THAT(volume.error().message, HasSubstr("ElementDataFile"));
}

// Found by review of volume_mha_fuzzer's first finding, confirmed with the
// fuzz binary (fuzz/corpus/volume_mha/crash-nan-direction.mha): finite entries whose
// determinant overflows to NaN passed the degeneracy check, and Volume's
// precondition then threw instead of the loader returning an error.
TEST(MetaImage, TransformMatrixWithNonFiniteDeterminantIsAnError) {
  TempDir dir;
  const fs::path path = dir.path() / "nan.mha";
  std::ofstream(path, std::ios::binary)
      << "NDims = 3\nDimSize = 2 2 2\nTransformMatrix = 1e200 1e200 0 1e200 1e200 0 0 0 1\n"
         "ElementType = MET_SHORT\nElementDataFile = LOCAL\n"
      << std::string(16, '\0');
  auto volume = LoadVolume(path);
  ASSERT_FALSE(volume.ok());
  EXPECT_THAT(volume.error().message, HasSubstr("degenerate TransformMatrix"));
}

// Found the same way (fuzz/corpus/volume_mha/oom-compressed-bomb.mha): a 100-byte file claiming
// 8192^3 compressed doubles made the loader allocate 4 TiB before inflating. Deflate cannot exceed
// 1032:1, so such a claim is refused before any allocation.
TEST(MetaImage, CompressedDataTooShortForDimSizeIsAnError) {
  TempDir dir;
  const fs::path path = dir.path() / "bomb.mha";
  std::string packed(compressBound(16), '\0');
  uLongf packed_size = static_cast<uLongf>(packed.size());
  const std::string raw(16, '\0');
  ASSERT_EQ(compress(reinterpret_cast<Bytef*>(packed.data()), &packed_size,
                     reinterpret_cast<const Bytef*>(raw.data()), 16),
            Z_OK);
  packed.resize(packed_size);
  std::ofstream(path, std::ios::binary)
      << "NDims = 3\nDimSize = 8192 8192 8192\nElementType = MET_DOUBLE\n"
         "CompressedData = True\nElementDataFile = LOCAL\n"
      << packed;
  auto volume = LoadVolume(path);
  ASSERT_FALSE(volume.ok());
  EXPECT_THAT(volume.error().message, HasSubstr("too short"));
}

TEST(LoadNrrd, RasSpaceIsConvertedToLps) {
  TempDir dir;
  const fs::path path = dir.path() / "v.nrrd";
  std::vector<std::int16_t> raw(24);
  for (int n = 0; n < 24; ++n)
    raw[static_cast<std::size_t>(n)] = static_cast<std::int16_t>(n * 10 - 100);
  {
    std::ofstream out(path, std::ios::binary);
    out << "NRRD0004\ntype: short\ndimension: 3\nspace: right-anterior-superior\n"
           "sizes: 4 3 2\nspace directions: (0.5,0,0) (0,0.7,0) (0,0,2)\n"
           "space origin: (10,20,30)\nendian: little\nencoding: raw\n\n";
    out.write(reinterpret_cast<const char*>(raw.data()), 48);
  }
  auto volume = LoadVolume(path);
  ASSERT_TRUE(volume.ok()) << volume.error().message;
  EXPECT_EQ(volume->dims(), Eigen::Vector3i(4, 3, 2));
  EXPECT_TRUE(volume->origin_mm().isApprox(Eigen::Vector3d(-10, -20, 30)));
  EXPECT_TRUE(volume->spacing_mm().isApprox(Eigen::Vector3d(0.5, 0.7, 2)));
  EXPECT_EQ(volume->OrientationCode(), "RAS");
  EXPECT_FLOAT_EQ(volume->At(3, 2, 1), 130.0f);  // index 23
  // A truncated file fails with teem's reason.
  fs::resize_file(path, fs::file_size(path) - 8);
  auto cut = LoadVolume(path);
  ASSERT_FALSE(cut.ok());
  EXPECT_THAT(cut.error().message, HasSubstr("v.nrrd"));
}

TEST(LoadInv3, ReadsInvesaliusCranium) {
  if (!fs::exists(testing::CraniumPath())) {
    GTEST_SKIP() << testing::CraniumPath() << " absent (Debian package invesalius-examples)";
  }
  auto volume = LoadVolume(testing::CraniumPath());
  ASSERT_TRUE(volume.ok()) << volume.error().message;
  EXPECT_EQ(volume->dims(), Eigen::Vector3i(256, 256, 108));
  EXPECT_NEAR(volume->spacing_mm().x(), 0.9570312, 1e-6);
  EXPECT_NEAR(volume->spacing_mm().z(), 1.5, 1e-9);
  const auto [lo, hi] = volume->HuRange();
  EXPECT_FLOAT_EQ(lo, -1024.0f);
  EXPECT_GT(hi, 2000.0f);  // bone and teeth
}

TEST(LoadInv3, NonArchiveIsAnError) {
  TempDir dir;
  const fs::path path = dir.path() / "fake.inv3";
  gzFile file = gzopen(path.string().c_str(), "wb");
  ASSERT_NE(file, nullptr);
  const std::string junk(2048, 'x');
  gzwrite(file, junk.data(), static_cast<unsigned>(junk.size()));
  gzclose(file);
  auto volume = LoadVolume(path);
  ASSERT_FALSE(volume.ok());
  EXPECT_THAT(volume.error().message, HasSubstr("fake.inv3"));
}

// One ustar entry (header block, data padded to 512-byte blocks).
std::string TarEntry(const std::string& name, const std::string& data) {
  std::string header(512, '\0');
  std::memcpy(header.data(), name.data(), name.size());
  char size[12];
  std::snprintf(size, sizeof(size), "%011o", static_cast<unsigned>(data.size()));
  std::memcpy(header.data() + 124, size, 11);
  std::memcpy(header.data() + 257, "ustar", 5);
  std::string padded = data;
  padded.resize((data.size() + 511) / 512 * 512, '\0');
  return header + padded;
}

// A 5 x 4 x 3 InVesalius project whose voxel i holds i - 30 HU, with a mask
// entry before matrix.dat (as InVesalius writes them) to be skipped.
std::string SmallInv3Tar() {
  const std::string plist =
      "<plist><dict><key>matrix</key><dict><key>dtype</key><string>int16</string>"
      "<key>shape</key><array><integer>3</integer><integer>4</integer><integer>5</integer>"
      "</array></dict><key>spacing</key><array><real>0.5</real><real>0.75</real>"
      "<real>2.0</real></array></dict></plist>";
  std::string matrix(60 * 2, '\0');
  for (int i = 0; i < 60; ++i) {
    const auto v = static_cast<std::int16_t>(i - 30);
    std::memcpy(matrix.data() + 2 * i, &v, 2);
  }
  return TarEntry("tmp/main.plist", plist) + TarEntry("tmp/mask_0.dat", std::string(1500, 'm')) +
         TarEntry("tmp/matrix.dat", matrix) + std::string(1024, '\0');
}

void WriteGzip(const fs::path& path, const std::string& bytes) {
  gzFile file = gzopen(path.string().c_str(), "wb");
  ASSERT_NE(file, nullptr);
  gzwrite(file, bytes.data(), static_cast<unsigned>(bytes.size()));
  gzclose(file);
}

TEST(LoadInv3, ReadsEveryVoxelOfASmallProject) {
  TempDir dir;
  const fs::path path = dir.path() / "small.inv3";
  WriteGzip(path, SmallInv3Tar());
  auto volume = LoadVolume(path);
  ASSERT_TRUE(volume.ok()) << volume.error().message;
  EXPECT_EQ(volume->dims(), Eigen::Vector3i(5, 4, 3));
  EXPECT_TRUE(volume->spacing_mm().isApprox(Eigen::Vector3d(0.5, 0.75, 2.0)));
  for (int i = 0; i < 60; ++i)
    EXPECT_EQ(volume->hu()[static_cast<size_t>(i)], static_cast<float>(i - 30)) << i;
  EXPECT_EQ(volume->HuRange(), std::make_pair(-30.0f, 29.0f));
}

TEST(LoadInv3, TruncatedProjectIsAnError) {
  TempDir dir;
  const std::string tar = SmallInv3Tar();
  const fs::path path = dir.path() / "cut.inv3";
  WriteGzip(path, tar);
  // Cut inside the deflate stream (before matrix.dat's last voxels).
  fs::resize_file(path, fs::file_size(path) * 2 / 3);
  auto volume = LoadVolume(path);
  ASSERT_FALSE(volume.ok());
  EXPECT_THAT(volume.error().message, HasSubstr("cut.inv3: truncated"));
  // The tar alone, not gzipped.
  std::ofstream(path, std::ios::binary | std::ios::trunc) << tar;
  auto plain = LoadVolume(path);
  ASSERT_FALSE(plain.ok());
  EXPECT_THAT(plain.error().message, HasSubstr("cut.inv3: truncated or not a gzipped tar"));
}

TEST(LoadVolume, MissingOrUnknownFilesAreClearErrors) {
  auto missing = LoadVolume("/nonexistent/ct.nii.gz");
  ASSERT_FALSE(missing.ok());
  EXPECT_THAT(missing.error().message, HasSubstr("/nonexistent/ct.nii.gz: no such file"));
  TempDir dir;
  std::ofstream(dir.path() / "scan.png") << "x";
  auto unknown = LoadVolume(dir.path() / "scan.png");
  ASSERT_FALSE(unknown.ok());
  EXPECT_THAT(unknown.error().message, HasSubstr("unknown volume format"));
}

TEST(WriteFileAtomically, LeavesNoTemporaryAndFailsInMissingFolder) {
  TempDir dir;
  ASSERT_TRUE(WriteFileAtomically(dir.path() / "a.txt", "abc").ok());
  EXPECT_EQ(fs::file_size(dir.path() / "a.txt"), 3u);
  EXPECT_EQ(std::distance(fs::directory_iterator(dir.path()), fs::directory_iterator()), 1);
  EXPECT_FALSE(WriteFileAtomically(dir.path() / "no/such/a.txt", "abc").ok());
}

}  // namespace
}  // namespace station::ct
