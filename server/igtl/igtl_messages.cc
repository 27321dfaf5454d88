// Packing of the station's OpenIGTLink messages on igtl::TransformMessage and
// igtl::StatusMessage.
#include "server/igtl/igtl_messages.h"

#include <igtlStatusMessage.h>
#include <igtlTimeStamp.h>
#include <igtlTransformMessage.h>

#include <cctype>

#include "core/files.h"

namespace station::server::igtl {
namespace {

std::string Cut(std::string text, size_t max_bytes) {
  if (text.size() > max_bytes) text.resize(max_bytes);
  return text;
}

// The header timestamp: seconds and nanoseconds since the Unix epoch (the
// library converts to the protocol's 32.32 fixed point).
void StampMessage(::igtl::MessageBase& message, int64_t t_us) {
  auto stamp = ::igtl::TimeStamp::New();
  const int64_t seconds = t_us >= 0 ? t_us / 1'000'000 : 0;
  const int64_t micros = t_us >= 0 ? t_us % 1'000'000 : 0;
  stamp->SetTime(static_cast<igtlUint32>(seconds), static_cast<igtlUint32>(micros * 1000));
  message.SetTimeStamp(stamp);
}

std::string PackedBytes(::igtl::MessageBase& message) {
  message.Pack();
  const auto* data = static_cast<const char*>(message.GetPackPointer());
  return std::string(data, static_cast<size_t>(message.GetPackSize()));
}

}  // namespace

ToolDeviceNames DeviceNamesFor(const std::string& tool_name) {
  const std::string frame = core::PlusFrameName(tool_name);
  return {Cut(frame + "ToTracker", kMaxDeviceName), Cut(frame + "TipToTracker", kMaxDeviceName)};
}

Eigen::Isometry3d TrackerFromTool(const core::PoseMessage& pose,
                                  const Eigen::Vector3d& tip_in_tool) {
  Eigen::Isometry3d m = Eigen::Isometry3d::Identity();
  m.linear() = pose.rotation.normalized().toRotationMatrix();
  // tip = R * tip_in_tool + t, so the tool origin sits at t.
  m.translation() = pose.tip - m.linear() * tip_in_tool;
  return m;
}

Eigen::Isometry3d TrackerFromTip(const core::PoseMessage& pose) {
  Eigen::Isometry3d m = Eigen::Isometry3d::Identity();
  m.linear() = pose.rotation.normalized().toRotationMatrix();
  m.translation() = pose.tip;
  return m;
}

Eigen::Matrix4d RasFromLps() { return Eigen::Vector4d(-1, -1, 1, 1).asDiagonal(); }

std::string PackTransform(const std::string& device_name, const Eigen::Matrix4d& matrix,
                          int64_t t_us) {
  auto message = ::igtl::TransformMessage::New();
  message->SetDeviceName(Cut(device_name, kMaxDeviceName).c_str());
  ::igtl::Matrix4x4 m;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) m[r][c] = static_cast<float>(matrix(r, c));
  message->SetMatrix(m);
  StampMessage(*message, t_us);
  return PackedBytes(*message);
}

std::string PackStatus(const std::string& device_name, int code, const std::string& error_name,
                       const std::string& status_text, int64_t t_us) {
  auto message = ::igtl::StatusMessage::New();
  message->SetDeviceName(Cut(device_name, kMaxDeviceName).c_str());
  message->SetCode(code);
  message->SetSubCode(0);
  message->SetErrorName(Cut(error_name, 20).c_str());
  message->SetStatusString(status_text.c_str());
  StampMessage(*message, t_us);
  return PackedBytes(*message);
}

}  // namespace station::server::igtl
