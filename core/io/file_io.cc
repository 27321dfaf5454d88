// File reading and atomic writing.
#include "core/io/file_io.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <random>
#include <sstream>

#include "core/io/data_folder.h"

namespace station::core {

Result<std::string> ReadTextFile(const std::filesystem::path& path, size_t max_bytes) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec))
    return Fail("cannot read '" + path.string() + "': no such file");
  if (std::filesystem::is_directory(path, ec))
    return Fail("cannot read '" + path.string() + "': it is a directory");
  const auto size = std::filesystem::file_size(path, ec);
  if (!ec && size > max_bytes) {
    return Fail("cannot read '" + path.string() + "': file is larger than " +
                std::to_string(max_bytes) + " bytes");
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) return Fail("cannot read '" + path.string() + "': " + std::strerror(errno));
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) return Fail("cannot read '" + path.string() + "': read error");
  return ss.str();
}

Status WriteFileAtomic(const std::filesystem::path& path, std::string_view contents) {
  const std::filesystem::path dir = path.has_parent_path() ? path.parent_path() : ".";
  std::error_code ec;
  if (!std::filesystem::is_directory(dir, ec)) {
    return Fail("cannot write '" + path.string() + "': folder '" + dir.string() +
                "' does not exist");
  }
  std::random_device rd;
  const std::filesystem::path tmp =
      dir / ("." + path.filename().string() + ".tmp" + std::to_string(rd() % 1000000));
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd < 0) return Fail("cannot write '" + path.string() + "': " + std::strerror(errno));
  size_t written = 0;
  while (written < contents.size()) {
    const ssize_t n = ::write(fd, contents.data() + written, contents.size() - written);
    if (n < 0) {
      if (errno == EINTR) continue;
      const std::string why = std::strerror(errno);
      ::close(fd);
      std::filesystem::remove(tmp, ec);
      return Fail("cannot write '" + path.string() + "': " + why);
    }
    written += static_cast<size_t>(n);
  }
  if (::fsync(fd) != 0 || ::close(fd) != 0) {
    const std::string why = std::strerror(errno);
    std::filesystem::remove(tmp, ec);
    return Fail("cannot write '" + path.string() + "': " + why);
  }
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    std::filesystem::remove(tmp, ec);
    return Fail("cannot write '" + path.string() + "': " + ec.message());
  }
  // The rename is durable only once the folder's entry is on disk.
  return SyncFolder(dir);
}

namespace {
template <typename T, typename Parse>
Result<T> Load(const std::filesystem::path& path, Parse parse) {
  auto text = ReadTextFile(path);
  if (!text.ok()) return text.error();
  return parse(*text, path.string());
}
}  // namespace

Result<Calibration> LoadCalibration(const std::filesystem::path& p) {
  return Load<Calibration>(p, ParseCalibration);
}
Result<ToolDefinition> LoadTool(const std::filesystem::path& p) {
  return Load<ToolDefinition>(p, ParseTool);
}

Result<std::vector<ToolDefinition>> LoadToolSet(const std::filesystem::path& p) {
  return Load<std::vector<ToolDefinition>>(p, ParseToolSet);
}
Result<PointSet> LoadPointSet(const std::filesystem::path& p) {
  return Load<PointSet>(p, ParsePointSet);
}
Result<PointObservations> LoadPointObservations(const std::filesystem::path& p) {
  return Load<PointObservations>(p, ParsePointObservations);
}
Result<CameraIntrinsicsFile> LoadCameraIntrinsics(const std::filesystem::path& p) {
  return Load<CameraIntrinsicsFile>(p, ParseCameraIntrinsics);
}
Result<Registration> LoadRegistration(const std::filesystem::path& p) {
  return Load<Registration>(p, ParseRegistration);
}
Result<std::vector<FrameMessage>> LoadFrameRecording(const std::filesystem::path& p) {
  // The reader's 256 MiB limit, as `calib` always had: about 1.7 million
  // frames, hours of four cameras; a larger file is refused, not swallowed.
  auto text = ReadTextFile(p);
  if (!text.ok()) return text.error();
  return ParseFrameRecording(*text, p.string());
}

}  // namespace station::core
