// Tests of the decoded-volume cache: hit, miss, stale source, corrupt entry,
// unwritable folder, the size bound and which sources are cached.
#include "ct/volume_cache.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <zlib.h>

#include <fstream>
#include <iterator>
#include <thread>

#include "ct/test_util.h"
#include "ct/volume_io.h"

namespace station::ct {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using testing::TempDir;

std::string ReadAll(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

void WriteAll(const fs::path& path, const std::string& bytes) {
  std::ofstream(path, std::ios::binary | std::ios::trunc) << bytes;
}

// A small oblique volume whose voxels depend on `seed`.
Volume TestVolume(int seed) {
  const Eigen::Vector3i dims(7, 5, 4);
  std::vector<float> hu(140);
  for (int n = 0; n < 140; ++n) hu[std::size_t(n)] = float((n * 37 + seed * 101) % 2000 - 1000);
  const Eigen::Matrix3d direction =
      Eigen::AngleAxisd(0.4, Eigen::Vector3d(1, -2, 3).normalized()).toRotationMatrix();
  return Volume(dims, Eigen::Vector3d(0.7, 0.8, 2.5), direction, Eigen::Vector3d(5, -6, 7),
                std::move(hu), "test");
}

// `volume` as a zlib-compressed MetaImage (CompressedData = True): a small
// compressed source, so these tests need no big CT.
void WriteCompressedMha(const Volume& volume, const fs::path& path) {
  const fs::path plain = path.string() + ".plain.mha";
  ASSERT_TRUE(WriteMetaImage(volume, plain).ok());
  std::string text = ReadAll(plain);
  fs::remove(plain);
  const std::string data_line = "ElementDataFile = LOCAL\n";
  const std::size_t split = text.find(data_line) + data_line.size();
  std::string header = text.substr(0, split);
  const std::string raw = text.substr(split);
  header.replace(header.find("CompressedData = False"), 22, "CompressedData = True");
  uLongf packed_size = compressBound(static_cast<uLong>(raw.size()));
  std::string packed(packed_size, '\0');
  ASSERT_EQ(
      compress2(reinterpret_cast<Bytef*>(packed.data()), &packed_size,
                reinterpret_cast<const Bytef*>(raw.data()), static_cast<uLong>(raw.size()), 6),
      Z_OK);
  packed.resize(packed_size);
  WriteAll(path, header + packed);
}

void ExpectSameVolume(const Volume& a, const Volume& b) {
  EXPECT_EQ(a.dims(), b.dims());
  EXPECT_EQ(a.spacing_mm(), b.spacing_mm());
  EXPECT_EQ(a.direction(), b.direction());
  EXPECT_EQ(a.origin_mm(), b.origin_mm());
  EXPECT_EQ(a.source(), b.source());
  EXPECT_TRUE(a.hu() == b.hu()) << "voxels differ";
}

VolumeCacheOptions CacheIn(const fs::path& folder) {
  VolumeCacheOptions options;
  options.folder = folder;
  return options;
}

TEST(LoadVolumeCached, MissWritesAPrivateEntryAndTheHitIsBitIdentical) {
  TempDir dir;
  const fs::path source = dir.path() / "pelvis.nii.gz";
  fs::copy_file(testing::PelvisCtPath(), source);
  const auto options = CacheIn(dir.path() / "cache" / "ct");
  auto decoded = LoadVolume(source);
  ASSERT_TRUE(decoded.ok()) << decoded.error().message;

  auto first = LoadVolumeCached(source, options);
  ASSERT_TRUE(first.ok()) << first.error().message;
  EXPECT_EQ(first->outcome, CacheOutcome::kWritten);
  ExpectSameVolume(first->volume, *decoded);
  const fs::path entry = CacheEntryPath(source, options);
  ASSERT_TRUE(fs::is_regular_file(entry));
  EXPECT_EQ(fs::status(entry).permissions() & fs::perms::all,
            fs::perms::owner_read | fs::perms::owner_write);

  auto second = LoadVolumeCached(source, options);
  ASSERT_TRUE(second.ok()) << second.error().message;
  EXPECT_EQ(second->outcome, CacheOutcome::kHit);
  ExpectSameVolume(second->volume, *decoded);
  EXPECT_NE(second->volume.serial(), decoded->serial());  // a volume of its own
}

TEST(LoadVolumeCached, AnEditedSourceIsStaleAndRewritten) {
  TempDir dir;
  const fs::path source = dir.path() / "ct.mha";
  WriteCompressedMha(TestVolume(1), source);
  const auto options = CacheIn(dir.path() / "cache");
  ASSERT_EQ(LoadVolumeCached(source, options)->outcome, CacheOutcome::kWritten);

  // Same name, new content (and so a new size, time or inode).
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  WriteCompressedMha(TestVolume(2), source);
  auto edited = LoadVolumeCached(source, options);
  ASSERT_TRUE(edited.ok()) << edited.error().message;
  EXPECT_EQ(edited->outcome, CacheOutcome::kRewritten);
  EXPECT_THAT(edited->detail, HasSubstr("stale"));
  ExpectSameVolume(edited->volume, *LoadVolume(source));
  EXPECT_EQ(LoadVolumeCached(source, options)->outcome, CacheOutcome::kHit);
}

TEST(LoadVolumeCached, ACorruptEntryFallsBackToTheSourceAndIsRewritten) {
  TempDir dir;
  const fs::path source = dir.path() / "ct.mha";
  WriteCompressedMha(TestVolume(3), source);
  const auto options = CacheIn(dir.path() / "cache");
  ASSERT_EQ(LoadVolumeCached(source, options)->outcome, CacheOutcome::kWritten);
  const fs::path entry = CacheEntryPath(source, options);
  const std::string good = ReadAll(entry);

  struct Case {
    std::string name, bytes, why;
  };
  std::string flipped_voxel = good, flipped_header = good;
  flipped_voxel[good.size() - 9] ^= 0x10;
  flipped_header[20] ^= 0x01;  // inside dims
  const std::vector<Case> cases = {
      {"voxel bit", flipped_voxel, "voxel checksum"},
      {"header bit", flipped_header, "header checksum"},
      {"truncated", good.substr(0, good.size() - 4), "does not match its header"},
      {"too short for a header", good.substr(0, 30), "truncated header"},
      {"not an entry", std::string(200, 'x'), "not an entry"},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.name);
    WriteAll(entry, c.bytes);
    auto loaded = LoadVolumeCached(source, options);
    ASSERT_TRUE(loaded.ok()) << loaded.error().message;
    EXPECT_EQ(loaded->outcome, CacheOutcome::kRewritten);
    EXPECT_THAT(loaded->detail, HasSubstr(c.why));
    ExpectSameVolume(loaded->volume, *LoadVolume(source));
    EXPECT_EQ(ReadAll(entry), good) << "the entry is written again";
  }
}

TEST(LoadVolumeCached, AnUnwritableFolderStillLoadsAndSaysWhy) {
  TempDir dir;
  const fs::path source = dir.path() / "ct.mha";
  WriteCompressedMha(TestVolume(4), source);
  // A file where the folder should be: no write can succeed, even as root
  // (which ignores a read-only mode).
  WriteAll(dir.path() / "blocked", "a file");
  const auto options = CacheIn(dir.path() / "blocked" / "ct");
  for (int n = 0; n < 2; ++n) {
    auto loaded = LoadVolumeCached(source, options);
    ASSERT_TRUE(loaded.ok()) << loaded.error().message;
    EXPECT_EQ(loaded->outcome, CacheOutcome::kUnavailable);
    EXPECT_THAT(loaded->detail, HasSubstr("cannot create"));
    EXPECT_THAT(loaded->detail, HasSubstr("blocked"));
    ExpectSameVolume(loaded->volume, *LoadVolume(source));
  }
}

TEST(LoadVolumeCached, KeepsTheMostRecentlyUsedEntriesWithinTheBound) {
  TempDir dir;
  auto options = CacheIn(dir.path() / "cache");
  options.max_entries = 2;
  std::vector<fs::path> sources;
  for (int n = 0; n < 3; ++n) {
    sources.push_back(dir.path() / ("ct" + std::to_string(n) + ".mha"));
    WriteCompressedMha(TestVolume(n), sources.back());
  }
  ASSERT_EQ(LoadVolumeCached(sources[0], options)->outcome, CacheOutcome::kWritten);
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  ASSERT_EQ(LoadVolumeCached(sources[1], options)->outcome, CacheOutcome::kWritten);
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  // A hit makes 0 the most recently used, so 1 goes when 2 is written.
  ASSERT_EQ(LoadVolumeCached(sources[0], options)->outcome, CacheOutcome::kHit);
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  ASSERT_EQ(LoadVolumeCached(sources[2], options)->outcome, CacheOutcome::kWritten);
  EXPECT_TRUE(fs::exists(CacheEntryPath(sources[0], options)));
  EXPECT_FALSE(fs::exists(CacheEntryPath(sources[1], options)));
  EXPECT_TRUE(fs::exists(CacheEntryPath(sources[2], options)));

  // A byte bound below two entries keeps only the newest.
  options.max_entries = 10;
  options.max_bytes = fs::file_size(CacheEntryPath(sources[2], options)) + 1;
  ASSERT_EQ(LoadVolumeCached(sources[1], options)->outcome, CacheOutcome::kWritten);
  std::size_t left = 0;
  for (const auto& e : fs::directory_iterator(options.folder)) left += e.is_regular_file();
  EXPECT_EQ(left, 1u);
  EXPECT_TRUE(fs::exists(CacheEntryPath(sources[1], options)));
}

TEST(LoadVolumeCached, AWriteRemovesTemporaryFilesLeftByInterruptedWrites) {
  TempDir dir;
  const fs::path source = dir.path() / "ct.mha";
  WriteCompressedMha(TestVolume(8), source);
  const auto options = CacheIn(dir.path() / "cache");
  fs::create_directories(options.folder);
  const fs::path stale = options.folder / "0123456789abcdef.ctvol.tmp.4242";
  const fs::path live = options.folder / "fedcba9876543210.ctvol.tmp.4343";
  WriteAll(stale, "half an entry");
  WriteAll(live, "being written");
  fs::last_write_time(stale, fs::file_time_type::clock::now() - std::chrono::hours(2));
  ASSERT_EQ(LoadVolumeCached(source, options)->outcome, CacheOutcome::kWritten);
  EXPECT_FALSE(fs::exists(stale));
  EXPECT_TRUE(fs::exists(live)) << "a write in progress elsewhere is left alone";
}

TEST(LoadVolumeCached, AVolumeOverTheBoundIsNotCached) {
  TempDir dir;
  const fs::path source = dir.path() / "ct.mha";
  WriteCompressedMha(TestVolume(5), source);
  auto options = CacheIn(dir.path() / "cache");
  options.max_bytes = 100;  // 140 voxels are 560 bytes
  auto loaded = LoadVolumeCached(source, options);
  ASSERT_TRUE(loaded.ok()) << loaded.error().message;
  EXPECT_EQ(loaded->outcome, CacheOutcome::kUnavailable);
  EXPECT_FALSE(fs::exists(CacheEntryPath(source, options)));
}

TEST(LoadVolumeCached, UncompressedSourcesAreReadDirectly) {
  TempDir dir;
  const fs::path source = dir.path() / "plain.mha";
  ASSERT_TRUE(WriteMetaImage(TestVolume(6), source).ok());
  const auto options = CacheIn(dir.path() / "cache");
  auto loaded = LoadVolumeCached(source, options);
  ASSERT_TRUE(loaded.ok()) << loaded.error().message;
  EXPECT_EQ(loaded->outcome, CacheOutcome::kNotCached);
  EXPECT_FALSE(fs::exists(options.folder));
}

TEST(LoadVolumeCached, ErrorsAreTheLoadersAndBadOptionsAreRefused) {
  TempDir dir;
  auto missing = LoadVolumeCached(dir.path() / "none.nii.gz", CacheIn(dir.path() / "cache"));
  ASSERT_FALSE(missing.ok());
  EXPECT_THAT(missing.error().message, HasSubstr("none.nii.gz: no such file"));
  const fs::path junk = dir.path() / "junk.inv3";
  WriteAll(junk, "not a tar");
  auto bad = LoadVolumeCached(junk, CacheIn(dir.path() / "cache"));
  ASSERT_FALSE(bad.ok());
  EXPECT_THAT(bad.error().message, HasSubstr("junk.inv3"));
  EXPECT_FALSE(fs::exists(dir.path() / "cache"));

  VolumeCacheOptions options;
  EXPECT_THAT(options.Validate().error().message, HasSubstr("folder"));
  options.folder = dir.path();
  options.max_entries = 0;
  EXPECT_THAT(options.Validate().error().message, HasSubstr("max_entries"));
  options.max_entries = 1;
  options.max_bytes = 0;
  EXPECT_THAT(options.Validate().error().message, HasSubstr("max_bytes"));
}

TEST(WorthCaching, CompressedFilesAndSeriesFoldersOnly) {
  TempDir dir;
  EXPECT_TRUE(WorthCaching(testing::PelvisCtPath()));
  EXPECT_TRUE(WorthCaching(testing::DicomSlabPath()));
  EXPECT_TRUE(WorthCaching(dir.path() / "x.inv3"));
  WriteCompressedMha(TestVolume(7), dir.path() / "z.mha");
  EXPECT_TRUE(WorthCaching(dir.path() / "z.mha"));
  ASSERT_TRUE(WriteMetaImage(TestVolume(7), dir.path() / "p.mha").ok());
  EXPECT_FALSE(WorthCaching(dir.path() / "p.mha"));
  WriteAll(dir.path() / "g.nrrd", "NRRD0004\ntype: short\nencoding: gzip\n\n");
  EXPECT_TRUE(WorthCaching(dir.path() / "g.nrrd"));
  WriteAll(dir.path() / "r.nrrd", "NRRD0004\ntype: short\nencoding: raw\n\n");
  EXPECT_FALSE(WorthCaching(dir.path() / "r.nrrd"));
  EXPECT_FALSE(WorthCaching(dir.path() / "v.nii"));
}

TEST(CacheKey, ChangesWithAnyFileOfASeries) {
  TempDir dir;
  const fs::path series = dir.path() / "series";
  fs::create_directories(series);
  WriteAll(series / "a.dcm", "one");
  WriteAll(series / "b.dcm", "two");
  auto before = CacheKey(series);
  ASSERT_TRUE(before.ok()) << before.error().message;
  EXPECT_EQ(*CacheKey(series), *before);
  WriteAll(series / "b.dcm", "three");
  EXPECT_NE(*CacheKey(series), *before);
  EXPECT_FALSE(CacheKey(dir.path() / "none").ok());
}

}  // namespace
}  // namespace station::ct
