// Helpers shared by the ct unit tests: temporary folders and data paths.
#pragma once

#include <cstdlib>
#include <filesystem>
#include <random>
#include <string>

namespace station::ct::testing {

// A fresh folder under the system temp dir, removed on destruction.
class TempDir {
 public:
  TempDir() {
    std::random_device rd;
    path_ = std::filesystem::temp_directory_path() /
            ("station-ct-test-" + std::to_string(rd()) + std::to_string(rd()));
    std::filesystem::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

// The repository root (ctest sets STATION_SOURCE_DIR; else the working dir).
inline std::filesystem::path SourceDir() {
  const char* dir = std::getenv("STATION_SOURCE_DIR");
  return dir != nullptr ? std::filesystem::path(dir) : std::filesystem::current_path();
}

inline std::filesystem::path PelvisCtPath() {
  return SourceDir() / "data/ct/totalseg-example-ct/example_ct.nii.gz";
}
inline std::filesystem::path DicomSlabPath() {
  return SourceDir() / "data/ct/totalseg-example-ct/dicom-upper-abdomen-slab";
}
// Debian package invesalius-examples.
inline std::filesystem::path CraniumPath() {
  return "/usr/share/doc/invesalius-examples/examples/Cranium.inv3";
}
// Debian package python3-pydicom.
inline std::filesystem::path PydicomTestFile(const std::string& name) {
  return std::filesystem::path("/usr/lib/python3/dist-packages/pydicom/data/test_files") / name;
}

}  // namespace station::ct::testing
