// Data folder lock, permissions and folder fsync (POSIX).
#include "core/io/data_folder.h"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <string>
#include <utility>

namespace station::core {
namespace {

constexpr const char* kLockFile = "station.lock";

std::string Errno() { return std::strerror(errno); }

// The PID the holder wrote into the lock file ("" when unreadable).
std::string HolderPid(int fd) {
  char buffer[32] = {};
  const ssize_t n = ::pread(fd, buffer, sizeof buffer - 1, 0);
  if (n <= 0) return "";
  std::string text(buffer, static_cast<size_t>(n));
  while (!text.empty() && (text.back() == '\n' || text.back() == ' ')) text.pop_back();
  return text.find_first_not_of("0123456789") == std::string::npos ? text : "";
}

Status WritePid(int fd, const std::filesystem::path& lock_path) {
  const std::string pid = std::to_string(::getpid()) + "\n";
  if (::ftruncate(fd, 0) != 0 ||
      ::pwrite(fd, pid.data(), pid.size(), 0) != static_cast<ssize_t>(pid.size())) {
    return Fail("cannot write '" + lock_path.string() + "': " + Errno());
  }
  return OkStatus();
}

// The folder exists and is 0700 (created so, or tightened).
Status PrivateFolder(const std::filesystem::path& folder) {
  std::error_code ec;
  std::filesystem::create_directories(folder, ec);
  if (ec) return Fail("cannot create data folder '" + folder.string() + "': " + ec.message());
  if (::chmod(folder.c_str(), 0700) != 0)
    return Fail("cannot make data folder '" + folder.string() + "' private: " + Errno());
  return OkStatus();
}

}  // namespace

Result<DataFolderLock> DataFolderLock::Acquire(const std::filesystem::path& folder) {
  STATION_RETURN_IF_ERROR(PrivateFolder(folder));
  const std::filesystem::path lock_path = folder / kLockFile;
  const int fd = ::open(lock_path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0600);
  if (fd < 0) return Fail("cannot open '" + lock_path.string() + "': " + Errno());
  if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
    const int error = errno;
    const std::string pid = HolderPid(fd);
    ::close(fd);
    if (error == EWOULDBLOCK) {
      return Fail("data folder '" + folder.string() + "' is in use by another station-server" +
                  (pid.empty() ? std::string() : " (PID " + pid + ")") +
                  ": stop it or give this one another --data");
    }
    return Fail("cannot lock '" + lock_path.string() + "': " + std::strerror(error));
  }
  DataFolderLock lock(folder, fd);
  STATION_RETURN_IF_ERROR(WritePid(fd, lock_path));
  return lock;
}

DataFolderLock::DataFolderLock(DataFolderLock&& other) noexcept
    : folder_(std::move(other.folder_)), fd_(std::exchange(other.fd_, -1)) {}

DataFolderLock& DataFolderLock::operator=(DataFolderLock&& other) noexcept {
  if (this != &other) {
    if (fd_ >= 0) ::close(fd_);
    folder_ = std::move(other.folder_);
    fd_ = std::exchange(other.fd_, -1);
  }
  return *this;
}

DataFolderLock::~DataFolderLock() {
  // Closing the descriptor releases the flock; the file stays (removing it
  // would race with a server that opened it meanwhile).
  if (fd_ >= 0) ::close(fd_);
}

Status MakeFilesPrivate(const std::filesystem::path& folder,
                        std::initializer_list<const char*> names) {
  for (const char* name : names) {
    const std::filesystem::path path = folder / name;
    if (::chmod(path.c_str(), 0600) != 0 && errno != ENOENT)
      return Fail("cannot make '" + path.string() + "' private: " + Errno());
  }
  return OkStatus();
}

Status SyncFolder(const std::filesystem::path& folder) {
  const std::filesystem::path path = folder.empty() ? std::filesystem::path(".") : folder;
  const int fd = ::open(path.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) return Fail("cannot open folder '" + path.string() + "' to sync it: " + Errno());
  const bool synced = ::fsync(fd) == 0;
  const std::string why = synced ? "" : Errno();
  ::close(fd);
  if (!synced) return Fail("cannot sync folder '" + path.string() + "': " + why);
  return OkStatus();
}

}  // namespace station::core
