// The station's data folder (--data): one server at a time, private to its
// user (it holds password hashes and trainee names), durable renames.
#pragma once

#include <filesystem>
#include <initializer_list>
#include <string>

#include "core/result.h"

namespace station::core {

// An exclusive lock on a data folder: flock(2) on `DATA/station.lock`, which
// holds the owner's PID. The kernel drops it when the process dies (kill -9
// included), so a stale lock file never blocks a restart. Move-only; the
// lock is released when the last owner is destroyed.
class DataFolderLock {
 public:
  // Creates `folder` (0700) if needed, makes an existing one 0700, and takes
  // the lock without waiting. Error when another process holds it: the
  // message names the folder and that process's PID.
  static Result<DataFolderLock> Acquire(const std::filesystem::path& folder);

  DataFolderLock(DataFolderLock&& other) noexcept;
  DataFolderLock& operator=(DataFolderLock&& other) noexcept;
  DataFolderLock(const DataFolderLock&) = delete;
  DataFolderLock& operator=(const DataFolderLock&) = delete;
  ~DataFolderLock();

  const std::filesystem::path& folder() const { return folder_; }

 private:
  DataFolderLock(std::filesystem::path folder, int fd) : folder_(std::move(folder)), fd_(fd) {}
  std::filesystem::path folder_;
  int fd_ = -1;
};

// Makes the files of `folder` named in `names` owner-only (0600) where they
// exist (e.g. a station.db created 0644 by an earlier build).
Status MakeFilesPrivate(const std::filesystem::path& folder,
                        std::initializer_list<const char*> names);

// fsync(2) of a folder: makes a rename or a new entry in it durable (a
// rename alone may be lost on power failure even when the file was synced).
Status SyncFolder(const std::filesystem::path& folder);

}  // namespace station::core
