// The pi-agent command line's camera sources: --help describes them, bad
// values name the field, and an rpicam: agent records through the stand-in.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cmath>
#include <cstdlib>
#include <fstream>
#include <iterator>
#include <nlohmann/json.hpp>
#include <string>

#include "core/protocol.h"
#include "pi-agent/capture/capture_test_support.h"

namespace station::agent {
namespace {

struct CliRun {
  int status = -1;
  std::string out, err;
};

CliRun RunPiAgent(const std::string& args) {
  const char* bin = std::getenv("STATION_BINARY_DIR");
  const auto dir = testing::TempDir("capture_cli");
  const std::string cmd = std::string(bin ? bin : "build/release") + "/bin/pi-agent " + args +
                          " >" + (dir / "out").string() + " 2>" + (dir / "err").string();
  const int rc = std::system(cmd.c_str());
  CliRun r;
  r.status = WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
  std::ifstream o(dir / "out"), e(dir / "err");
  r.out.assign(std::istreambuf_iterator<char>(o), {});
  r.err.assign(std::istreambuf_iterator<char>(e), {});
  return r;
}

TEST(PiAgentCameraSources, HelpDescribesThemAndBadValuesNameTheField) {
  const CliRun help = RunPiAgent("--help");
  EXPECT_EQ(help.status, 0);
  for (const char* part : {"rpicam:[key=value,...]", "v4l2:/dev/videoN", "format=auto|mjpeg|yuyv",
                           "lock=on|off", "settle=S"})
    EXPECT_NE(help.out.find(part), std::string::npos) << part;

  CliRun bad = RunPiAgent("--source rpicam:width=1000");
  EXPECT_EQ(bad.status, 1);
  EXPECT_NE(bad.err.find("pi-agent: error: rpicam: width: must be a multiple of 64"),
            std::string::npos)
      << bad.err;
  bad = RunPiAgent("--source v4l2:/dev/video0,format=h264");
  EXPECT_EQ(bad.status, 1);
  EXPECT_NE(bad.err.find("pi-agent: error: v4l2: format: expected mjpeg, yuyv or auto"),
            std::string::npos)
      << bad.err;
  bad = RunPiAgent("--source /dev/video97");
  EXPECT_EQ(bad.status, 1);
  EXPECT_NE(bad.err.find("pi-agent: error: v4l2 /dev/video97: cannot open"), std::string::npos)
      << bad.err;
}

TEST(PiAgentCameraSources, AnRpicamAgentRecordsFramesStampedWithSensorTime) {
  const auto dir = testing::TempDir("capture_cli_rec");
  const std::string rec = (dir / "rec.jsonl").string();
  const CliRun run = RunPiAgent(std::string("--source rpicam:width=640,height=480,settle=0.2,"
                                            "command=") +
                                FAKE_RPICAM_VID + " --max-frames 5 --out " + rec);
  ASSERT_EQ(run.status, 0) << run.err;
  EXPECT_NE(run.err.find("timestamps sensor"), std::string::npos) << run.err;
  const auto lines = testing::ReadJsonLines(rec);
  ASSERT_EQ(lines.size(), 5u);
  for (size_t i = 1; i < lines.size(); ++i) {
    // Sensor stamps of a 30 fps camera: whole frame periods apart (the
    // stand-in's exposure slots, converted to the agent's clock to ~1 us),
    // never the agent's own, irregular reading times.
    constexpr double kPeriodUs = 1e6 / 30.0;
    const double dt = lines[i]["t_us"].get<double>() - lines[i - 1]["t_us"].get<double>();
    const double periods = std::round(dt / kPeriodUs);
    EXPECT_GE(periods, 1.0) << i;
    EXPECT_NEAR(dt, periods * kPeriodUs, 20.0) << i;
  }
}

}  // namespace
}  // namespace station::agent
