// Tests of the DICOM series loader on generated series with the usual faults
// and on real scanner files.
#include "ct/dicom_io.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <random>

#include "ct/dicom_meta_check.h"
#include "ct/test_util.h"

namespace station::ct {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using testing::TempDir;

constexpr int kRows = 12;
constexpr int kCols = 16;
constexpr double kDz = 2.5;

// HU that identifies the voxel, so any mis-sorting shows.
float Pattern(int i, int j, int k) { return static_cast<float>(10 * i + 100 * j + 1000 * k - 900); }

DicomSlice MakeSlice(int k) {
  DicomSlice s;
  s.rows = kRows;
  s.cols = kCols;
  s.spacing_i_mm = 0.8;
  s.spacing_j_mm = 0.7;
  s.position_mm = Eigen::Vector3d(-20, 15, 40 + k * kDz);
  s.slice_thickness_mm = kDz;
  s.intercept = -1024;
  s.instance_number = k + 1;
  s.hu.resize(kRows * kCols);
  for (int j = 0; j < kRows; ++j) {
    for (int i = 0; i < kCols; ++i) s.hu[j * kCols + i] = Pattern(i, j, k);
  }
  return s;
}

DicomWriteInfo SeriesInfo() {
  DicomWriteInfo info;
  info.series_uid = "1.2.826.0.1.3680043.8.498.1";
  info.study_uid = "1.2.826.0.1.3680043.8.498.2";
  return info;
}

void WriteSlices(const fs::path& dir, const std::vector<DicomSlice>& slices,
                 const DicomWriteInfo& info = SeriesInfo()) {
  for (std::size_t n = 0; n < slices.size(); ++n) {
    // Names deliberately unrelated to position.
    const fs::path file = dir / (std::string("img") + std::to_string((n * 7919) % 1000) + ".dcm");
    ASSERT_TRUE(WriteDicomSlice(slices[n], info, file).ok());
  }
}

TEST(LoadDicomSeries, SortsShuffledFilesByPositionNotInstanceNumber) {
  TempDir dir;
  std::vector<DicomSlice> slices;
  for (int k = 0; k < 6; ++k) slices.push_back(MakeSlice(k));
  std::mt19937 rng(3);
  std::shuffle(slices.begin(), slices.end(), rng);
  // Instance numbers that contradict the positions.
  for (std::size_t n = 0; n < slices.size(); ++n) slices[n].instance_number = static_cast<int>(n);
  WriteSlices(dir.path(), slices);
  auto volume = LoadDicomSeries(dir.path());
  ASSERT_TRUE(volume.ok()) << volume.error().message;
  EXPECT_EQ(volume->dims(), Eigen::Vector3i(kCols, kRows, 6));
  EXPECT_NEAR(volume->spacing_mm().x(), 0.8, 1e-9);
  EXPECT_NEAR(volume->spacing_mm().y(), 0.7, 1e-9);
  EXPECT_NEAR(volume->spacing_mm().z(), kDz, 1e-6);
  EXPECT_TRUE(volume->origin_mm().isApprox(Eigen::Vector3d(-20, 15, 40)));
  EXPECT_EQ(volume->OrientationCode(), "LPS");
  for (int k = 0; k < 6; ++k) {
    for (int j = 0; j < kRows; j += 5) {
      for (int i = 0; i < kCols; i += 3) ASSERT_FLOAT_EQ(volume->At(i, j, k), Pattern(i, j, k));
    }
  }
}

TEST(LoadDicomSeries, SpacingComesFromPositionsNotSliceThickness) {
  TempDir dir;
  std::vector<DicomSlice> slices;
  for (int k = 0; k < 4; ++k) {
    slices.push_back(MakeSlice(k));
    slices.back().slice_thickness_mm = 5.0;  // overlapping reconstruction
  }
  WriteSlices(dir.path(), slices);
  auto volume = LoadDicomSeries(dir.path());
  ASSERT_TRUE(volume.ok()) << volume.error().message;
  EXPECT_NEAR(volume->spacing_mm().z(), kDz, 1e-6);
}

TEST(LoadDicomSeries, AppliesEachSlicesRescale) {
  TempDir dir;
  std::vector<DicomSlice> slices;
  const double slopes[4] = {1.0, 0.5, 2.0, 1.0};
  const double intercepts[4] = {-1024, -1000, -2048, 0};
  for (int k = 0; k < 4; ++k) {
    slices.push_back(MakeSlice(k));
    slices.back().slope = slopes[k];
    slices.back().intercept = intercepts[k];
  }
  WriteSlices(dir.path(), slices);
  auto volume = LoadDicomSeries(dir.path());
  ASSERT_TRUE(volume.ok()) << volume.error().message;
  for (int k = 0; k < 4; ++k) {
    // Stored values are rounded, so a slope of 2 quantises to 2 HU.
    EXPECT_NEAR(volume->At(5, 7, k), Pattern(5, 7, k), slopes[k] / 2 + 1e-3) << "slice " << k;
  }
}

TEST(LoadDicomSeries, MissingSliceIsAnError) {
  TempDir dir;
  std::vector<DicomSlice> slices;
  for (int k = 0; k < 6; ++k) {
    if (k != 3) slices.push_back(MakeSlice(k));
  }
  WriteSlices(dir.path(), slices);
  auto volume = LoadDicomSeries(dir.path());
  ASSERT_FALSE(volume.ok());
  EXPECT_THAT(volume.error().message, HasSubstr("missing slice"));
}

TEST(LoadDicomSeries, DuplicatePositionIsAnError) {
  TempDir dir;
  std::vector<DicomSlice> slices;
  for (int k = 0; k < 4; ++k) slices.push_back(MakeSlice(k));
  slices.push_back(MakeSlice(2));
  WriteSlices(dir.path(), slices);
  auto volume = LoadDicomSeries(dir.path());
  ASSERT_FALSE(volume.ok());
  EXPECT_THAT(volume.error().message, HasSubstr("duplicate slice position"));
}

TEST(LoadDicomSeries, WrongModalityIsAnError) {
  TempDir dir;
  std::vector<DicomSlice> slices = {MakeSlice(0), MakeSlice(1)};
  DicomWriteInfo info = SeriesInfo();
  info.modality = "MR";
  WriteSlices(dir.path(), slices, info);
  auto volume = LoadDicomSeries(dir.path());
  ASSERT_FALSE(volume.ok());
  EXPECT_THAT(volume.error().message, HasSubstr("modality is 'MR'"));
}

TEST(LoadDicomSeries, MixedSeriesIsAnError) {
  TempDir dir;
  WriteSlices(dir.path(), {MakeSlice(0), MakeSlice(1)});
  DicomWriteInfo other = SeriesInfo();
  other.series_uid = "1.2.826.0.1.3680043.8.498.99";
  ASSERT_TRUE(WriteDicomSlice(MakeSlice(2), other, dir.path() / "other.dcm").ok());
  auto volume = LoadDicomSeries(dir.path());
  ASSERT_FALSE(volume.ok());
  EXPECT_THAT(volume.error().message, HasSubstr("more than one series"));
}

TEST(LoadDicomSeries, TruncatedFileIsAnErrorNamingIt) {
  TempDir dir;
  WriteSlices(dir.path(), {MakeSlice(0), MakeSlice(1), MakeSlice(2)});
  const fs::path victim = dir.path() / "img919.dcm";  // the second slice's name
  ASSERT_TRUE(fs::exists(victim));
  fs::resize_file(victim, fs::file_size(victim) - 100);
  auto volume = LoadDicomSeries(dir.path());
  ASSERT_FALSE(volume.ok());
  EXPECT_THAT(volume.error().message, HasSubstr("img919.dcm"));
}

TEST(LoadDicomSeries, SkipsNonDicomFilesAndRejectsEmptyFolders) {
  TempDir dir;
  std::ofstream(dir.path() / "README.txt") << "not a DICOM file\n";
  auto empty = LoadDicomSeries(dir.path());
  ASSERT_FALSE(empty.ok());
  EXPECT_THAT(empty.error().message, HasSubstr("no DICOM CT files"));
  WriteSlices(dir.path(), {MakeSlice(0), MakeSlice(1)});
  auto volume = LoadDicomSeries(dir.path());
  ASSERT_TRUE(volume.ok()) << volume.error().message;
  EXPECT_EQ(volume->dims().z(), 2);
  EXPECT_FALSE(LoadDicomSeries(dir.path() / "nope").ok());
}

TEST(LoadDicomSeries, ResamplesGantryTilt) {
  // Tilted gantry: the image plane is rotated about x by the tilt while the
  // table steps along z, so slice origins drift along the column direction.
  TempDir dir;
  const double tilt = 15.0 * M_PI / 180.0;
  const Eigen::Vector3d col_dir(0, std::cos(tilt), std::sin(tilt));
  auto field = [](const Eigen::Vector3d& p) { return 2.0 * p.x() + 3.0 * p.y() + 5.0 * p.z(); };
  std::vector<DicomSlice> slices;
  for (int k = 0; k < 6; ++k) {
    DicomSlice s = MakeSlice(k);
    s.col_dir = col_dir;
    s.position_mm = Eigen::Vector3d(-5, 2, 10 + k * kDz);
    s.gantry_tilt_deg = 15.0;
    for (int j = 0; j < kRows; ++j) {
      for (int i = 0; i < kCols; ++i) {
        const Eigen::Vector3d p =
            s.position_mm + i * s.spacing_i_mm * s.row_dir + j * s.spacing_j_mm * col_dir;
        s.hu[j * kCols + i] = static_cast<float>(field(p));
      }
    }
    slices.push_back(s);
  }
  WriteSlices(dir.path(), slices);
  auto volume = LoadDicomSeries(dir.path());
  ASSERT_TRUE(volume.ok()) << volume.error().message;
  const Eigen::Matrix3d& r = volume->direction();
  EXPECT_TRUE((r.transpose() * r).isIdentity(1e-9));
  EXPECT_NEAR(volume->spacing_mm().z(), kDz * std::cos(tilt), 1e-6);
  EXPECT_GT(volume->dims().y(), kRows);  // grown to hold the drift
  // Bilinear resampling reproduces a linear field exactly wherever the
  // output voxel had source data on all sides.
  const Eigen::Affine3d patient_from_index = volume->PatientFromIndex();
  int checked = 0;
  for (int k = 0; k < 6; ++k) {
    for (int j = 0; j < volume->dims().y(); ++j) {
      for (int i = 0; i < volume->dims().x(); ++i) {
        const Eigen::Vector3d p = patient_from_index * Eigen::Vector3d(i, j, k);
        const Eigen::Vector3d local = p - slices[static_cast<std::size_t>(k)].position_mm;
        const double si = local.dot(Eigen::Vector3d::UnitX()) / 0.8;
        const double sj = local.dot(col_dir) / 0.7;
        if (si < 0 || sj < 0 || si > kCols - 1 || sj > kRows - 1) continue;
        // Stored as int16: values round to 1 HU.
        ASSERT_NEAR(volume->At(i, j, k), field(p), 1.0) << i << "," << j << "," << k;
        ++checked;
      }
    }
  }
  EXPECT_GT(checked, 6 * (kRows - 2) * (kCols - 1));
}

TEST(LoadDicomSeries, ReadsRealJpeg2000SlabWithEmptyUids) {
  auto volume = LoadDicomSeries(testing::DicomSlabPath());
  ASSERT_TRUE(volume.ok()) << volume.error().message;
  EXPECT_EQ(volume->dims(), Eigen::Vector3i(512, 512, 20));
  EXPECT_NEAR(volume->spacing_mm().x(), 0.9765625, 1e-6);
  EXPECT_NEAR(volume->spacing_mm().z(), 2.0, 1e-3);  // positions step 2 mm, thickness 3
  EXPECT_NEAR(volume->origin_mm().z(), -804.5, 1e-3);
  const auto [lo, hi] = volume->HuRange();
  EXPECT_FLOAT_EQ(lo, -1024.0f);
  EXPECT_FLOAT_EQ(hi, 1839.0f);
}

TEST(ReadDicomSlice, ParsesPydicomCtHeader) {
  const fs::path file = testing::PydicomTestFile("CT_small.dcm");
  if (!fs::exists(file)) GTEST_SKIP() << file << " absent (Debian package python3-pydicom)";
  auto slice = ReadDicomSlice(file, /*read_pixels=*/true);
  ASSERT_TRUE(slice.ok()) << slice.error().message;
  EXPECT_EQ(slice->modality, "CT");
  EXPECT_EQ(slice->rows, 128);
  EXPECT_EQ(slice->cols, 128);
  EXPECT_NEAR(slice->spacing_i_mm, 0.661468, 1e-6);
  EXPECT_TRUE(slice->position_mm.isApprox(Eigen::Vector3d(-158.135803, -179.035797, -75.699997)));
  EXPECT_DOUBLE_EQ(slice->intercept, -1024.0);
  EXPECT_EQ(slice->hu.size(), 128u * 128u);
  // A one-file series loads, with the slice thickness as its spacing.
  TempDir dir;
  fs::copy_file(file, dir.path() / "CT_small.dcm");
  auto volume = LoadDicomSeries(dir.path());
  ASSERT_TRUE(volume.ok()) << volume.error().message;
  EXPECT_EQ(volume->dims(), Eigen::Vector3i(128, 128, 1));
  EXPECT_NEAR(volume->spacing_mm().z(), 5.0, 1e-9);
}

TEST(ReadDicomSlice, RealNonCtAndTruncatedFilesAreRejected) {
  const fs::path mr = testing::PydicomTestFile("MR_small.dcm");
  const fs::path truncated = testing::PydicomTestFile("MR_truncated.dcm");
  if (!fs::exists(mr) || !fs::exists(truncated))
    GTEST_SKIP() << "python3-pydicom test files absent";
  TempDir dir;
  fs::copy_file(mr, dir.path() / "MR_small.dcm");
  auto volume = LoadDicomSeries(dir.path());
  ASSERT_FALSE(volume.ok());
  EXPECT_THAT(volume.error().message, HasSubstr("not CT"));
  auto slice = ReadDicomSlice(truncated, /*read_pixels=*/true);
  ASSERT_FALSE(slice.ok());
  EXPECT_THAT(slice.error().message, HasSubstr("MR_truncated.dcm"));
}

// Found by volume_dcm_fuzzer (fuzz/corpus/volume_dcm/crash-gdcm-assert-file-
// meta.dcm): a byte inserted into the first meta element makes GDCM read the
// group as implicit VR, take a 72 MB length and, when the value is not there,
// abort in assert(0 && "Should not happen") (gdcmFileMetaInformation.cxx).
TEST(LoadDicomSeries, MalformedFileMetaGroupIsAnErrorNotAnAbort) {
  const fs::path found = "fuzz/corpus/volume_dcm/crash-gdcm-assert-file-meta.dcm";
  ASSERT_TRUE(fs::exists(found)) << "run from the source folder";
  TempDir dir;
  fs::copy_file(found, dir.path() / "slice.dcm");
  for (bool pixels : {false, true}) {
    auto slice = ReadDicomSlice(dir.path() / "slice.dcm", pixels);
    ASSERT_FALSE(slice.ok());
    EXPECT_THAT(slice.error().message, HasSubstr("slice.dcm: malformed file meta information"));
    EXPECT_THAT(slice.error().message, HasSubstr("runs past the end of the 1174-byte file"));
  }
  auto volume = LoadDicomSeries(dir.path());
  ASSERT_FALSE(volume.ok());
  EXPECT_THAT(volume.error().message, HasSubstr("malformed file meta information"));
}

// The bytes of one slice as WriteDicomSlice writes it (explicit VR meta group).
std::string SliceBytes(const TempDir& dir) {
  const fs::path file = dir.path() / "one.dcm";
  EXPECT_TRUE(WriteDicomSlice(MakeSlice(0), SeriesInfo(), file).ok());
  std::ifstream in(file, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

TEST(CheckFileMetaGroup, AcceptsWrittenSlicesAndFilesWithoutMetaGroup) {
  TempDir dir;
  const std::string bytes = SliceBytes(dir);
  EXPECT_TRUE(CheckFileMetaGroup(bytes, bytes.size()).ok());
  // The head alone is enough when the group fits in it.
  EXPECT_TRUE(CheckFileMetaGroup(std::string_view(bytes).substr(0, 600), bytes.size()).ok());
  EXPECT_TRUE(CheckFileMetaGroup("not a DICOM file\n", 17).ok());
}

TEST(CheckFileMetaGroup, RefusesLengthsPastTheEndAndFilesEndingInTheGroup) {
  TempDir dir;
  const std::string bytes = SliceBytes(dir);
  // (0002,0001) OB: tag, "OB", 2 reserved bytes, then its 32-bit length.
  const std::size_t ob = bytes.find(std::string("\x02\x00\x01\x00OB", 6));
  ASSERT_NE(ob, std::string::npos);
  std::string longer = bytes;
  longer.replace(ob + 8, 4, std::string("\x00\x00\x00\x10", 4));  // 256 MiB
  const auto past = CheckFileMetaGroup(longer, longer.size());
  ASSERT_FALSE(past.ok());
  EXPECT_THAT(past.error().message, HasSubstr("element length 268435456 at byte"));
  std::string undefined = bytes;
  undefined.replace(ob + 8, 4, std::string("\xff\xff\xff\xff", 4));
  EXPECT_THAT(CheckFileMetaGroup(undefined, undefined.size()).error().message,
              HasSubstr("undefined length"));
  // Cut right after the first meta element: GDCM would assert reading the next tag.
  const std::size_t after_length = 132 + 12;
  const auto cut = CheckFileMetaGroup(bytes.substr(0, after_length), after_length);
  ASSERT_FALSE(cut.ok());
  EXPECT_THAT(cut.error().message, HasSubstr("ends inside the group"));
  // Each of these reaches GDCM's reader only after the check: an error, never an abort.
  const fs::path file = dir.path() / "bad.dcm";
  std::ofstream(file, std::ios::binary) << longer;
  auto slice = ReadDicomSlice(file, /*read_pixels=*/true);
  ASSERT_FALSE(slice.ok());
  EXPECT_THAT(slice.error().message, HasSubstr("bad.dcm: malformed file meta information"));
}

}  // namespace
}  // namespace station::ct
