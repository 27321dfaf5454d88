// Tests of the data folder lock, its permissions and the folder sync.
#include "core/io/data_folder.h"

#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <fstream>
#include <string>

#include "core/io/file_io.h"
#include "tests/support/temp_dir.h"

namespace station::core {
namespace {

namespace fs = std::filesystem;

unsigned Mode(const fs::path& path) {
  struct stat st {};
  EXPECT_EQ(::stat(path.c_str(), &st), 0) << path;
  return st.st_mode & 0777;
}

// A second server on the same folder is refused, naming the folder and the
// holder's PID; the lock is free again once its holder is gone.
TEST(DataFolderLock, SecondHolderIsRefusedUntilTheFirstReleases) {
  const fs::path dir = station::testing::MakeTempDir("data_lock") / "data";
  {
    auto first = DataFolderLock::Acquire(dir);
    ASSERT_TRUE(first.ok()) << first.error().message;
    // flock conflicts between two open descriptions, even in one process.
    auto second = DataFolderLock::Acquire(dir);
    ASSERT_FALSE(second.ok());
    const std::string& message = second.error().message;
    EXPECT_NE(message.find(dir.string()), std::string::npos) << message;
    EXPECT_NE(message.find("PID " + std::to_string(::getpid())), std::string::npos) << message;
    // Moving the lock keeps it held.
    DataFolderLock moved = std::move(first).value();
    EXPECT_FALSE(DataFolderLock::Acquire(dir).ok());
  }
  EXPECT_TRUE(DataFolderLock::Acquire(dir).ok());
  fs::remove_all(dir.parent_path());
}

TEST(DataFolderLock, MakesTheFolderPrivate) {
  const fs::path root = station::testing::MakeTempDir("data_mode");
  const fs::path fresh = root / "fresh", old = root / "old";
  fs::create_directories(old);
  ASSERT_EQ(::chmod(old.c_str(), 0755), 0);
  ASSERT_TRUE(DataFolderLock::Acquire(fresh).ok());
  ASSERT_TRUE(DataFolderLock::Acquire(old).ok());
  EXPECT_EQ(Mode(fresh), 0700u);
  EXPECT_EQ(Mode(old), 0700u);
  EXPECT_EQ(Mode(old / "station.lock"), 0600u);
  fs::remove_all(root);
}

TEST(MakeFilesPrivate, TightensExistingFilesAndSkipsMissingOnes) {
  const fs::path dir = station::testing::MakeTempDir("data_private");
  std::ofstream(dir / "station.db") << "x";
  ASSERT_EQ(::chmod((dir / "station.db").c_str(), 0644), 0);
  ASSERT_TRUE(MakeFilesPrivate(dir, {"station.db", "station.db-wal"}).ok());
  EXPECT_EQ(Mode(dir / "station.db"), 0600u);
  EXPECT_FALSE(fs::exists(dir / "station.db-wal"));
  fs::remove_all(dir);
}

TEST(SyncFolder, SyncsAFolderAndNamesAMissingOne) {
  const fs::path dir = station::testing::MakeTempDir("data_sync");
  EXPECT_TRUE(SyncFolder(dir).ok());
  const auto missing = SyncFolder(dir / "nope");
  ASSERT_FALSE(missing.ok());
  EXPECT_NE(missing.error().message.find((dir / "nope").string()), std::string::npos);
  // WriteFileAtomic syncs the folder after its rename; its result is there.
  ASSERT_TRUE(WriteFileAtomic(dir / "a.json", "{}").ok());
  EXPECT_EQ(ReadTextFile(dir / "a.json").value(), "{}");
  fs::remove_all(dir);
}

}  // namespace
}  // namespace station::core
