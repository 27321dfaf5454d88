// File helpers at the edge of the pure core: whole-file reads with clear
// errors, and atomic writes (temp file + rename) so no partial file is left.
#pragma once

#include <filesystem>
#include <string>
#include <string_view>

#include "core/files.h"
#include "core/result.h"

namespace station::core {

// Reads a whole file; errors name the path ("cannot read 'x.json': No such file").
// Files larger than `max_bytes` are refused.
Result<std::string> ReadTextFile(const std::filesystem::path& path,
                                 size_t max_bytes = size_t{256} << 20);

// Writes `contents` to `path` atomically: a temp file in the same folder is
// written, flushed and renamed over `path`, and the folder synced (the
// rename survives a power cut). On failure nothing is left.
Status WriteFileAtomic(const std::filesystem::path& path, std::string_view contents);

// Read + parse helpers: errors name the file (and line, for JSON).
Result<Calibration> LoadCalibration(const std::filesystem::path& path);
Result<ToolDefinition> LoadTool(const std::filesystem::path& path);
Result<std::vector<ToolDefinition>> LoadToolSet(const std::filesystem::path& path);
Result<PointSet> LoadPointSet(const std::filesystem::path& path);
Result<PointObservations> LoadPointObservations(const std::filesystem::path& path);
Result<CameraIntrinsicsFile> LoadCameraIntrinsics(const std::filesystem::path& path);
Result<Registration> LoadRegistration(const std::filesystem::path& path);
// A *.jsonl recording's frame messages (ParseFrameRecording), of any size.
Result<std::vector<FrameMessage>> LoadFrameRecording(const std::filesystem::path& path);

}  // namespace station::core
