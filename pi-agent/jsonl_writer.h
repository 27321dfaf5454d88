// A line-per-record file (recordings, ground truth) that appears under its
// name only when complete: lines go to a temporary file beside it, renamed
// over the target by Commit().
#pragma once

#include <cstdio>
#include <filesystem>
#include <string>
#include <string_view>

#include "core/result.h"

namespace station::agent {

class JsonlWriter {
 public:
  // Error if the folder does not exist or the file cannot be created.
  static core::Result<std::unique_ptr<JsonlWriter>> Open(const std::filesystem::path& path);
  ~JsonlWriter();  // commits if not done yet
  JsonlWriter(const JsonlWriter&) = delete;
  JsonlWriter& operator=(const JsonlWriter&) = delete;

  // Appends `line` and a newline. Not thread-safe.
  core::Status Write(std::string_view line);
  // Flushes, closes and renames into place. Idempotent.
  core::Status Commit();
  const std::filesystem::path& path() const { return path_; }
  int64_t lines() const { return lines_; }

 private:
  JsonlWriter(std::filesystem::path path, std::filesystem::path tmp, std::FILE* file);

  std::filesystem::path path_, tmp_;
  std::FILE* file_ = nullptr;
  int64_t lines_ = 0;
  bool failed_ = false;
};

}  // namespace station::agent
