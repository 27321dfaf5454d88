// Compiled-in fallback of the bundled demo calibration (data/demo/).
#pragma once

#include <string_view>

namespace station::server::app {

// The demo calibration.json text (the tool falls back to core::ThesisProbe()).
std::string_view DemoCalibrationJson();

}  // namespace station::server::app
