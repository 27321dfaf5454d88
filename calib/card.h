// Calibration card: a machine-readable quality record written beside every
// calibration output (`<output minus .json>.card.json`), plus its readable
// summary. The server exposes it through /api/cameras (docs/calibration.md).
#pragma once

#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "core/result.h"

namespace station::calib {

struct CardInput {
  std::string role;  // "frame", "obs", "intrinsics", "recording", ...
  std::string path;
  std::string sha256;  // of the file's bytes; empty if it could not be read
};

struct CardCamera {
  std::string name;
  double rms_px = 0.0;
  int observations = 0;
  double max_rms_px = 0.0;  // threshold
  bool pass = false;
};

struct CalibrationCard {
  std::string command;      // "frame", "intrinsics", "wand", "pivot", "register"
  std::string created_utc;  // ISO 8601, e.g. 2026-12-13T19:30:00Z
  std::string output;       // the calibration output the card describes
  std::vector<CardInput> inputs;
  std::vector<CardCamera> cameras;
  std::map<std::string, double> metrics;     // e.g. reconstruction_rms_mm
  std::map<std::string, double> thresholds;  // same keys prefixed max_/min_
  bool pass = false;
  std::vector<std::string> summary;  // the readable summary, one line each
};

// calibration.json -> calibration.card.json; left.cam.json -> left.cam.card.json.
std::filesystem::path CardPathFor(const std::filesystem::path& output);

// SHA-256 (hex) of a file's bytes; empty on read failure.
std::string Sha256OfFile(const std::filesystem::path& path);

// Current UTC time as ISO 8601 with seconds.
std::string NowUtcIso8601();

std::string EncodeCard(const CalibrationCard& card);
core::Result<CalibrationCard> ParseCard(const std::string& text, const std::string& source);

// Writes the card atomically beside `card.output`.
core::Status WriteCard(const CalibrationCard& card);

}  // namespace station::calib
