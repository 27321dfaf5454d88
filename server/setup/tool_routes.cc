// The tool resource.
#include "server/setup/tool_routes.h"

#include <limits>
#include <utility>

#include "core/json_doc.h"

namespace station::server::setup {

using nlohmann::json;

core::ToolShaft ShaftOf(const core::ToolDefinition& tool) {
  if (tool.shaft) return *tool.shaft;
  core::ToolShaft shaft;
  shaft.diameter_mm = kDefaultShaftDiameterMm;
  double nearest = std::numeric_limits<double>::infinity();
  for (const auto& [id, p] : tool.markers_in_tool) {
    const double d = (p - tool.tip_in_tool).norm();
    // A marker at the tip gives no direction (the file checks rule out all of them there).
    if (d > 1e-6 && d < nearest) {
      nearest = d;
      shaft.axis = (p - tool.tip_in_tool) / d;
      shaft.length_mm = d;
    }
  }
  return shaft;
}

json ToolJson(const core::ToolDefinition& tool) {
  json markers = json::array();
  for (const auto& [id, p] : tool.markers_in_tool) {
    markers.push_back({{"id", id}, {"xyz", core::ToJson(p)}});
  }
  const core::ToolShaft shaft = ShaftOf(tool);
  json out = {
      {"name", tool.name},
      {"markers", markers},
      {"tip", core::ToJson(tool.tip_in_tool)},
      {"shaft",
       {{"axis", core::ToJson(shaft.axis)},
        {"length_mm", shaft.length_mm},
        {"diameter_mm", shaft.diameter_mm}}},
      {"material", tool.material.empty() ? std::string(kDefaultToolMaterial) : tool.material}};
  // Our extension: the reference tool fixed to the phantom (docs/interfaces.md).
  if (!tool.role.empty()) out["role"] = tool.role;
  return out;
}

void AddToolRoutes(server::net::Router& router,
                   std::function<std::vector<core::ToolDefinition>()> tools_in_force) {
  router.Add("GET", "/api/tools",
             [tools_in_force = std::move(tools_in_force)](const server::net::HttpRequest&) {
               json tools = json::array();
               for (const auto& tool : tools_in_force()) tools.push_back(ToolJson(tool));
               return server::net::JsonResponse({{"tools", tools}});
             });
}

}  // namespace station::server::setup
