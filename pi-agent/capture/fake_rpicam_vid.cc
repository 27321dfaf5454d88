// Test stand-in for rpicam-vid: takes the options pi-agent passes, writes
// the same byte streams (raw I420, full range, on stdout; one `txt` metadata
// record per frame, in libcamera's ControlValue::toString format, to the
// --metadata file) from the synthetic scene, with a simulated auto exposure
// and white balance that converge over the first frames unless fixed with
// --shutter/--gain/--awbgains.
//
// Environment: FAKE_RPICAM_DIR  writes run-N.log (argv, then "seq sensor_ns"
//                               per frame) and run-N.gt.jsonl (ground truth)
//              FAKE_RPICAM_NO_TIMESTAMP=1  omit SensorTimestamp
//              FAKE_RPICAM_EXIT_AFTER=N    exit with status 3 after N frames
//              FAKE_RPICAM_LENS=1          report LensPosition (an AF camera)
#include <time.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <opencv2/imgproc.hpp>
#include <set>
#include <string>
#include <thread>

#include "pi-agent/frame_source.h"

namespace {

// The converged auto exposure / white balance of the simulated camera.
constexpr double kExposureUs = 12000, kGain = 2.0, kRed = 1.9, kBlue = 1.6;
constexpr int64_t kLatencyNs = 25'000'000;  // exposure start to output

int64_t MonotonicNs() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return int64_t{ts.tv_sec} * 1000000000 + ts.tv_nsec;
}

void SleepUntilNs(int64_t t) {
  const int64_t d = t - MonotonicNs();
  if (d > 0) std::this_thread::sleep_for(std::chrono::nanoseconds(d));
}

[[noreturn]] void Die(const std::string& message) {
  std::fprintf(stderr, "fake-rpicam-vid: %s\n", message.c_str());
  std::exit(255);
}

std::map<std::string, std::string> ParseArgs(int argc, char** argv) {
  const std::set<std::string> with_value = {
      "--camera",   "--width",          "--height",       "--framerate",
      "--codec",    "--timeout",        "--metadata",     "--metadata-format",
      "-o",         "--tuning-file",    "--shutter",      "--gain",
      "--awbgains", "--autofocus-mode", "--lens-position"};
  const std::set<std::string> flags = {"--nopreview", "--flush"};
  std::map<std::string, std::string> args;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (flags.count(a)) {
      args[a] = "1";
    } else if (with_value.count(a) && i + 1 < argc) {
      args[a] = argv[++i];
    } else {
      Die("unrecognised option '" + a + "'");
    }
  }
  if (args["--codec"] != "yuv420") Die("--codec must be yuv420 here");
  if (args["-o"] != "-") Die("-o must be - here");
  if (args["--metadata-format"] != "txt") Die("--metadata-format must be txt here");
  if (args["--metadata"].empty()) Die("--metadata needed");
  return args;
}

volatile std::sig_atomic_t g_stop = 0;
extern "C" void OnTerm(int) { g_stop = 1; }

// BGR to full-range I420 (sYCC), chroma as 2x2 means. False once the reader
// went away.
bool WriteI420(const cv::Mat& bgr) {
  cv::Mat ycrcb, planes[3], cr, cb;
  cv::cvtColor(bgr, ycrcb, cv::COLOR_BGR2YCrCb);
  cv::split(ycrcb, planes);
  cv::resize(planes[1], cr, cv::Size(bgr.cols / 2, bgr.rows / 2), 0, 0, cv::INTER_AREA);
  cv::resize(planes[2], cb, cv::Size(bgr.cols / 2, bgr.rows / 2), 0, 0, cv::INTER_AREA);
  for (const cv::Mat* m : {&planes[0], &cb, &cr}) {
    const auto* p = m->ptr<uint8_t>();
    size_t left = m->total(), done = 0;
    while (left > 0) {
      const ssize_t n = ::write(1, p + done, left);
      if (n <= 0) return false;
      done += static_cast<size_t>(n);
      left -= static_cast<size_t>(n);
    }
  }
  return true;
}

struct Exposure {
  double exposure_us, gain, red, blue;
};

// Auto exposure converges from 40% of the target, halving the gap each
// frame; fixed values win.
Exposure ExposureAt(int64_t k, std::map<std::string, std::string>& args) {
  const double approach = 1.0 - 0.6 * std::pow(0.5, static_cast<double>(k));
  Exposure e{kExposureUs * approach, kGain, kRed - 0.4 * (1 - approach),
             kBlue + 0.3 * (1 - approach)};
  if (!args["--shutter"].empty()) e.exposure_us = std::atof(args["--shutter"].c_str());
  if (!args["--gain"].empty()) e.gain = std::atof(args["--gain"].c_str());
  if (!args["--awbgains"].empty() &&
      std::sscanf(args["--awbgains"].c_str(), "%lf,%lf", &e.red, &e.blue) != 2)
    Die("bad --awbgains");
  return e;
}

cv::Mat Expose(const cv::Mat& scene, const Exposure& e) {
  const double level = e.exposure_us * e.gain / (kExposureUs * kGain);
  cv::Mat out;
  scene.convertTo(out, CV_32FC3);
  cv::multiply(out, cv::Scalar(level * e.blue / kBlue, level, level * e.red / kRed), out);
  out.convertTo(out, CV_8UC3);
  return out;
}

std::string Record(int64_t sensor_ns, const Exposure& e, double fps) {
  std::string r;
  if (!std::getenv("FAKE_RPICAM_NO_TIMESTAMP"))
    r += "SensorTimestamp=" + std::to_string(sensor_ns) + "\n";
  r += "ScalerCrop=(0, 0)/4608x2592\n";
  r += "ExposureTime=" + std::to_string(static_cast<int>(std::lround(e.exposure_us))) + "\n";
  r += "AnalogueGain=" + std::to_string(static_cast<float>(e.gain)) + "\n";
  r += "DigitalGain=" + std::to_string(1.0f) + "\n";
  r += "ColourGains=[ " + std::to_string(static_cast<float>(e.red)) + ", " +
       std::to_string(static_cast<float>(e.blue)) + " ]\n";
  r += "SensorBlackLevels=[ 4096, 4096, 4096, 4096 ]\n";
  if (std::getenv("FAKE_RPICAM_LENS")) r += "LensPosition=" + std::to_string(2.5f) + "\n";
  r += "FrameDuration=" + std::to_string(static_cast<int64_t>(1e6 / fps)) + "\n";
  return r + "\n";
}

}  // namespace

int main(int argc, char** argv) {
  // End cleanly on SIGTERM or a closed pipe, so the ground truth is committed.
  std::signal(SIGTERM, OnTerm);
  std::signal(SIGPIPE, SIG_IGN);
  auto args = ParseArgs(argc, argv);
  const int width = std::atoi(args["--width"].c_str()),
            height = std::atoi(args["--height"].c_str());
  const double fps = std::atof(args["--framerate"].c_str());
  std::string log_path, gt;
  if (const char* dir = std::getenv("FAKE_RPICAM_DIR")) {
    int run = 0;
    while (std::filesystem::exists(std::string(dir) + "/run-" + std::to_string(run) + ".log"))
      ++run;
    log_path = std::string(dir) + "/run-" + std::to_string(run) + ".log";
    gt = ",gt=" + std::string(dir) + "/run-" + std::to_string(run) + ".gt.jsonl";
  }
  std::ofstream log;
  if (!log_path.empty()) {
    log.open(log_path);
    for (int i = 0; i < argc; ++i) log << (i ? " " : "") << argv[i];
    log << "\n" << std::flush;
  }
  station::agent::SourceOptions so;
  auto scene = station::agent::OpenFrameSource("sim:width=" + std::to_string(width) +
                                                   ",height=" + std::to_string(height) +
                                                   ",noise=1,light=0,distance=400,decoys=0" + gt,
                                               so);
  if (!scene.ok()) Die(scene.error().message);
  // Like rpicam-vid: the metadata file opens (blocking on a FIFO) at start.
  std::ofstream metadata(args["--metadata"]);
  const char* exit_after = std::getenv("FAKE_RPICAM_EXIT_AFTER");
  const int64_t start = MonotonicNs();
  for (int64_t k = 0; !g_stop; ++k) {
    if (exit_after && k >= std::atoll(exit_after)) return 3;
    // A sensor exposes on its own schedule: the stamp is the frame's slot,
    // not the moment this process (perhaps late on a loaded host) woke up.
    const int64_t sensor_ns = start + static_cast<int64_t>(static_cast<double>(k) * 1e9 / fps);
    SleepUntilNs(sensor_ns);
    auto frame = (*scene)->Next();
    if (!frame.ok() || !frame->has_value()) Die("scene ended");
    const Exposure e = ExposureAt(k, args);
    const cv::Mat image = Expose((*frame)->bgr, e);
    SleepUntilNs(sensor_ns + kLatencyNs);
    if (log.is_open()) log << k << " " << sensor_ns << "\n" << std::flush;
    if (!WriteI420(image)) return 0;
    metadata << Record(sensor_ns, e, fps) << std::flush;
    if (!metadata) return 0;
  }
  return 0;
}
