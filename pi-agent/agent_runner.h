// The pi-agent main loop: capture and segment on the calling thread, stream
// on the client's network thread, record, upload full-resolution stills the
// server asks for (board captures), and report statistics.
#pragma once

#include <atomic>
#include <cstdio>
#include <string>

#include "core/result.h"
#include "pi-agent/frame_source.h"
#include "pi-agent/segmenter.h"
#include "pi-agent/ws_client.h"

namespace station::agent {

struct AgentOptions {
  std::string server;  // ws://HOST:PORT or wss://HOST:PORT; empty = no streaming
  std::string token;
  TlsVerify tls;  // wss://: --ca FILE or --pin SHA256 (else the system's CAs)
  std::string camera = "left";
  std::string source;
  std::string out;     // recording (JSONL of frame messages); empty = none
  std::string config;  // marker config JSON; empty = defaults
  // This camera's intrinsics (a .cam.json, as `calib intrinsics` writes);
  // empty = unknown. Sets segment_options.lens (SegmentOptions).
  std::string intrinsics;
  bool stats = false;  // print the --stats line to `stats_out` at exit
  SourceOptions source_options;
  SegmentOptions segment_options;
  std::string pace = "auto";  // on | off | auto (on when streaming)
  int64_t max_frames = 0;     // 0 = until the source ends or a signal
  int preview_every = 0;      // send a preview every N frames; 0 = never
  double connect_timeout_s = 3.0;
  int max_retries = -1;
  size_t queue_frames = 64;
};

// `{"frames":N,"segment_ms_mean":..,"segment_ms_p99":..,"fps":..}` (spec 5).
struct AgentStats {
  int64_t frames = 0;
  double segment_ms_mean = 0;
  double segment_ms_p99 = 0;
  double fps = 0;
  std::string ToJson() const;
};

// Runs until the source ends, max_frames, or `*stop` becomes true (signal
// handlers set it). Errors are one line, ready to print.
core::Result<AgentStats> RunAgent(const AgentOptions& options, const std::atomic<bool>& stop);

}  // namespace station::agent
