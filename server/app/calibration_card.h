// The calibration card that `calib` writes beside its output
// (calibration.json -> calibration.card.json, docs/calibration.md), read by
// the server to show in /api/cameras and to record with each session.
#pragma once

#include <filesystem>
#include <nlohmann/json.hpp>

#include "core/result.h"

namespace station::server::app {

// calibration.json -> calibration.card.json (same folder).
std::filesystem::path CardPathFor(const std::filesystem::path& calibration_path);

// The card beside `calibration_path`: null when there is none; an error names
// the file when it exists but is not a card (not JSON, no "card_version": 1).
core::Result<nlohmann::json> LoadCardBeside(const std::filesystem::path& calibration_path);

}  // namespace station::server::app
