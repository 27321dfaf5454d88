// Temp folders for tests.
#include "tests/support/temp_dir.h"

#include <random>
#include <stdexcept>

namespace station::testing {

std::filesystem::path MakeTempDir(const std::string& prefix) {
  std::random_device rd;
  for (int attempt = 0; attempt < 100; ++attempt) {
    const auto dir = std::filesystem::temp_directory_path() / (prefix + "-" + std::to_string(rd()));
    if (std::filesystem::create_directory(dir)) return dir;
  }
  throw std::runtime_error("cannot create a temp folder");
}

}  // namespace station::testing
