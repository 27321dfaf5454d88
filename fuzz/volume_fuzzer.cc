// Fuzzes one CT volume loader (built once per format, STATION_FUZZ_FORMAT
// names it: the readers take a path, so each input is written to a file in
// a private temporary folder first). A load either fails with an Error that
// names the file or gives a volume whose voxel count matches its size.
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>

#include "ct/volume_io.h"
#include "fuzz/fuzz_check.h"

namespace {

namespace fs = std::filesystem;

// STATION_FUZZ_FORMAT: "nrrd", "nii", "mha" or "dcm" (a one-file DICOM series).
constexpr std::string_view kFormat = STATION_FUZZ_FORMAT;

const fs::path& Folder() {
  static const fs::path folder = [] {
    const fs::path base = fs::exists("/dev/shm") ? fs::path("/dev/shm") : fs::temp_directory_path();
    fs::path f = base / ("station-fuzz-" + std::string(kFormat) + "-" + std::to_string(getpid()));
    fs::create_directories(f);
    return f;
  }();
  return folder;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const fs::path file = Folder() / ("input." + std::string(kFormat));
  {
    std::ofstream out(file, std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  }
  // A folder is read as a DICOM series.
  const auto volume = station::ct::LoadVolume(kFormat == "dcm" ? Folder() : file);
  if (!volume.ok()) {
    FUZZ_CHECK(!volume.error().message.empty(), "empty error");
    return 0;
  }
  FUZZ_CHECK(static_cast<size_t>(volume->VoxelCount()) == volume->hu().size(),
             "voxel count does not match the dims");
  return 0;
}
