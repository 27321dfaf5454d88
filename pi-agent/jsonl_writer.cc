// Temporary-file-and-rename writer for JSONL outputs.
#include "pi-agent/jsonl_writer.h"

#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <memory>

namespace station::agent {

core::Result<std::unique_ptr<JsonlWriter>> JsonlWriter::Open(const std::filesystem::path& path) {
  const std::filesystem::path dir = path.has_parent_path() ? path.parent_path() : ".";
  std::error_code ec;
  if (!std::filesystem::is_directory(dir, ec)) {
    return core::Fail("cannot write '" + path.string() + "': folder '" + dir.string() +
                      "' does not exist");
  }
  if (std::filesystem::is_directory(path, ec))
    return core::Fail("cannot write '" + path.string() + "': it is a folder");
  const std::filesystem::path tmp =
      dir / ("." + path.filename().string() + ".part" + std::to_string(::getpid()));
  std::FILE* f = std::fopen(tmp.c_str(), "wb");
  if (f == nullptr)
    return core::Fail("cannot write '" + path.string() + "': " + std::strerror(errno));
  return std::unique_ptr<JsonlWriter>(new JsonlWriter(path, tmp, f));
}

JsonlWriter::JsonlWriter(std::filesystem::path path, std::filesystem::path tmp, std::FILE* file)
    : path_(std::move(path)), tmp_(std::move(tmp)), file_(file) {}

JsonlWriter::~JsonlWriter() { (void)Commit(); }

core::Status JsonlWriter::Write(std::string_view line) {
  if (file_ == nullptr) return core::Fail("cannot write '" + path_.string() + "': already closed");
  if (std::fwrite(line.data(), 1, line.size(), file_) != line.size() ||
      std::fputc('\n', file_) == EOF) {
    failed_ = true;
    return core::Fail("cannot write '" + path_.string() + "': " + std::strerror(errno));
  }
  ++lines_;
  return core::OkStatus();
}

core::Status JsonlWriter::Commit() {
  if (file_ == nullptr) return core::OkStatus();
  const bool flushed = std::fflush(file_) == 0 && ::fsync(::fileno(file_)) == 0;
  std::fclose(file_);
  file_ = nullptr;
  std::error_code ec;
  if (failed_ || !flushed) {
    std::filesystem::remove(tmp_, ec);
    return core::Fail("cannot write '" + path_.string() + "': write failed, nothing written");
  }
  std::filesystem::rename(tmp_, path_, ec);
  if (ec) {
    std::filesystem::remove(tmp_, ec);
    return core::Fail("cannot write '" + path_.string() + "': " + ec.message());
  }
  return core::OkStatus();
}

}  // namespace station::agent
