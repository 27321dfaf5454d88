// GET /api/tools (public, spec section 6): the tools in force with their
// markers, tip and shaft, so that the web app draws each tool it tracks.
#pragma once

#include <functional>
#include <nlohmann/json.hpp>
#include <vector>

#include "core/rigid_fit.h"
#include "server/net/router.h"

namespace station::server::setup {

// The shaft's diameter when the tool file gives none: the thesis probe's
// (web/js/geometry.js PROBE.shaftDiameterMm).
constexpr double kDefaultShaftDiameterMm = 4.0;
// The material when the tool file gives none: an arthroscopic probe's.
constexpr const char* kDefaultToolMaterial = "steel";

// The tool's shaft, tool frame: the file's, or else from the tip to the
// marker nearest to it (the thesis probe's marker 1, as web/js/geometry.js
// PROBE draws it) with kDefaultShaftDiameterMm.
core::ToolShaft ShaftOf(const core::ToolDefinition& tool);

// {"name","markers":[{"id","xyz"}],"tip":[x,y,z],
//  "shaft":{"axis":[x,y,z],"length_mm","diameter_mm"},"material"}, tool frame, mm.
nlohmann::json ToolJson(const core::ToolDefinition& tool);

// Adds GET /api/tools -> {"tools":[ToolJson(tool), ...]} for every tool in
// force, in tracking order. The hook is called on I/O threads: it must be
// quick and thread-safe.
void AddToolRoutes(server::net::Router& router,
                   std::function<std::vector<core::ToolDefinition>()> tools_in_force);

}  // namespace station::server::setup
