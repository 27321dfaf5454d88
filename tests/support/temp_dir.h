// A fresh temp folder for tests that write files.
#pragma once

#include <filesystem>
#include <string>

namespace station::testing {

// A fresh empty folder under the system temp folder, named `prefix`-NNN
// (removed by the caller).
std::filesystem::path MakeTempDir(const std::string& prefix);

}  // namespace station::testing
