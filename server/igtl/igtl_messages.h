// OpenIGTLink messages of the station (spec section 6): the tool's and its
// tip's TRANSFORMs from a live pose, the registration as TrackerToCT, and
// STATUS, packed with Debian's OpenIGTLink library (protocol v1 headers).
// Pure: no sockets, no clocks.
#pragma once

#include <Eigen/Geometry>
#include <cstdint>
#include <string>

#include "core/protocol.h"
#include "core/rigid_transform.h"

namespace station::server::igtl {

// OpenIGTLink device names hold at most 20 bytes.
inline constexpr size_t kMaxDeviceName = 20;

// The device names a tool's poses go out under: "<Frame>ToTracker" and
// "<Frame>TipToTracker", cut to kMaxDeviceName bytes.
struct ToolDeviceNames {
  std::string tool;  // e.g. "ProbeToTracker"
  std::string tip;   // e.g. "ProbeTipToTracker"
};
ToolDeviceNames DeviceNamesFor(const std::string& tool_name);

// world_from_tool of a visible pose (tracker = world frame, mm): the pose's
// rotation, and the translation that puts `tip_in_tool` on the pose's tip.
Eigen::Isometry3d TrackerFromTool(const core::PoseMessage& pose,
                                  const Eigen::Vector3d& tip_in_tool);
// The tip frame: the tool's axes with the origin at the tip.
Eigen::Isometry3d TrackerFromTip(const core::PoseMessage& pose);

// The CT's patient RAS frame (Slicer's) from the CT's LPS frame: x and y negated.
Eigen::Matrix4d RasFromLps();

// A packed TRANSFORM message (header + body, ready to write) named
// `device_name`, with `t_us` (microseconds since the Unix epoch) as the
// header timestamp. The library packs float32: about 7 significant digits.
std::string PackTransform(const std::string& device_name, const Eigen::Matrix4d& matrix,
                          int64_t t_us);

// A packed STATUS message. `code` is an igtl::StatusMessage code (1 = OK);
// `error_name` at most 20 bytes (cut), `status_text` free text.
std::string PackStatus(const std::string& device_name, int code, const std::string& error_name,
                       const std::string& status_text, int64_t t_us);

}  // namespace station::server::igtl
