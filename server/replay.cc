// Recording replay.
#include "server/replay.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <fstream>
#include <thread>

namespace station::server {

core::Result<std::vector<core::FrameMessage>> LoadRecording(const std::filesystem::path& path) {
  std::ifstream in(path);
  if (!in) return core::Fail("cannot read '" + path.string() + "': no such file or not readable");
  std::vector<core::FrameMessage> frames;
  std::string line;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    auto msg = core::ParseAgentMessage(line);
    if (!msg.ok())
      return core::Fail(path.string() + ":" + std::to_string(line_no) + ": " + msg.error().message);
    auto* frame = std::get_if<core::FrameMessage>(&*msg);
    if (!frame) {
      return core::Fail(path.string() + ":" + std::to_string(line_no) +
                        ": expected a frame message (recordings hold frames only)");
    }
    frames.push_back(std::move(*frame));
  }
  if (in.bad()) return core::Fail("cannot read '" + path.string() + "': read error");
  return frames;
}

ReplaySummary Replay(const std::vector<core::FrameMessage>& frames, StationServer& server,
                     bool fast, const std::atomic<bool>& stop) {
  ReplaySummary summary;
  if (frames.empty()) return summary;
  const auto start = std::chrono::steady_clock::now();
  const int64_t t0 = frames.front().t_us;
  for (const auto& frame : frames) {
    if (stop.load()) break;
    if (!fast) {
      const int64_t offset_us = std::max<int64_t>(0, frame.t_us - t0);
      std::this_thread::sleep_until(start + std::chrono::microseconds(offset_us));
    }
    auto status = server.FeedFrame(frame);
    if (!status.ok()) {
      if (summary.rejected++ == 0) spdlog::warn("replay: {}", status.error().message);
      continue;
    }
    ++summary.frames;
  }
  server.EndFeed();
  return summary;
}

}  // namespace station::server
