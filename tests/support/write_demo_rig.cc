// Writes the bundled demo station files (data/demo/): the synthetic rig's
// calibration, the thesis probe and the thesis calibration frame.
//   write_demo_rig OUTPUT_DIR
#include <cstdio>
#include <filesystem>

#include "core/files.h"
#include "core/io/file_io.h"
#include "tests/support/synthetic_rig.h"

int main(int argc, char** argv) {
  if (argc != 2 || std::string(argv[1]) == "--help") {
    std::fprintf(stderr, "usage: write_demo_rig OUTPUT_DIR\n");
    return argc == 2 ? 0 : 2;
  }
  namespace core = station::core;
  const std::filesystem::path dir = argv[1];
  const auto rig = station::testing::MakeRig();
  const std::pair<const char*, std::string> files[] = {
      {"calibration.json", core::EncodeCalibration(station::testing::RigCalibration(rig))},
      {"tool.json", core::EncodeTool(core::ThesisProbe())},
      {"frame.json", core::EncodePointSet(station::testing::ThesisFrame())}};
  for (const auto& [name, text] : files) {
    if (auto s = core::WriteFileAtomic(dir / name, text); !s.ok()) {
      std::fprintf(stderr, "write_demo_rig: %s\n", s.error().message.c_str());
      return 1;
    }
  }
  return 0;
}
