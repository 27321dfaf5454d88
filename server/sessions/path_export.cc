// JSON and CSV encoders of a recorded path.
#include "server/sessions/path_export.h"

#include <Eigen/Geometry>
#include <cctype>
#include <charconv>
#include <cstdio>
#include <nlohmann/json.hpp>

#include "core/files.h"

namespace station::server::sessions {
namespace {

// Shortest text that reads back to the same double.
void AppendNumber(std::string& out, double value) {
  char buf[32];
  const auto r = std::to_chars(buf, buf + sizeof buf, value);
  out.append(buf, r.ptr);
}

void AppendNumber(std::string& out, int64_t value) {
  char buf[24];
  const auto r = std::to_chars(buf, buf + sizeof buf, value);
  out.append(buf, r.ptr);
}

nlohmann::json CameraList(const std::string& joined) {
  nlohmann::json list = nlohmann::json::array();
  size_t i = 0;
  while (i < joined.size()) {
    const size_t comma = joined.find(',', i);
    const size_t end = comma == std::string::npos ? joined.size() : comma;
    if (end > i) list.push_back(joined.substr(i, end - i));
    i = end + 1;
  }
  return list;
}

}  // namespace

std::string PathToJson(std::span<const Sample> samples) {
  nlohmann::json out = nlohmann::json::array();
  for (const Sample& s : samples) {
    if (!s.visible) continue;
    out.push_back({{"t_us", s.t_us},
                   {"tip", {s.tip[0], s.tip[1], s.tip[2]}},
                   {"rotation", {s.rotation[0], s.rotation[1], s.rotation[2], s.rotation[3]}},
                   {"rms_mm", s.rms_mm},
                   {"cameras", CameraList(s.cameras)},
                   {"view", s.view}});
  }
  // Names come from the calibration and browsers: replace invalid UTF-8
  // rather than throw.
  return out.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
}

std::string CsvField(std::string_view text) {
  std::string value;
  if (!text.empty() && (text.front() == '=' || text.front() == '+' || text.front() == '-' ||
                        text.front() == '@' || text.front() == '\t' || text.front() == '\r')) {
    value.push_back('\'');
  }
  value.append(text);
  if (value.find_first_of(",\"\r\n") == std::string::npos) return value;
  std::string quoted = "\"";
  for (char c : value) {
    if (c == '"') quoted.push_back('"');
    quoted.push_back(c);
  }
  quoted.push_back('"');
  return quoted;
}

std::string PathToCsv(const SessionRecord& session, std::span<const Sample> samples) {
  std::string out =
      "session,trainee,task,t_us,visible,x_mm,y_mm,z_mm,qw,qx,qy,qz,rms_mm,cameras,view\r\n";
  // The per-session prefix is the same on every row.
  std::string prefix;
  AppendNumber(prefix, session.id);
  prefix += ',' + CsvField(session.trainee) + ',' + CsvField(session.task) + ',';
  out.reserve(out.size() + samples.size() * (prefix.size() + 120));
  for (const Sample& s : samples) {
    out += prefix;
    AppendNumber(out, s.t_us);
    out += s.visible ? ",1," : ",0,";
    if (s.visible) {
      for (double v : s.tip) {
        AppendNumber(out, v);
        out += ',';
      }
      for (double v : s.rotation) {
        AppendNumber(out, v);
        out += ',';
      }
      AppendNumber(out, s.rms_mm);
    } else {
      out += ",,,,,,,";
    }
    // Camera names are separated by ';' inside the field.
    std::string cameras = s.cameras;
    for (char& c : cameras)
      if (c == ',') c = ';';
    out += ',' + CsvField(cameras) + ',' + CsvField(s.view) + "\r\n";
  }
  return out;
}

}  // namespace station::server::sessions

namespace station::server::sessions {
namespace {

// A header value on one line (MetaIO reads to the end of the line).
std::string OneLine(std::string text) {
  for (char& c : text) {
    if (c == '\r' || c == '\n') c = ' ';
  }
  return text;
}

void AppendMatrix(std::string& out, const Eigen::Matrix4d& m) {
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) {
      if (r + c > 0) out += ' ';
      AppendNumber(out, m(r, c));
    }
  }
}

// Seconds with six decimals, exact from the integer microseconds.
std::string Seconds(int64_t t_us) {
  char buf[40];
  const int64_t a = t_us < 0 ? -t_us : t_us;
  std::snprintf(buf, sizeof buf, "%s%lld.%06lld", t_us < 0 ? "-" : "",
                static_cast<long long>(a / 1'000'000), static_cast<long long>(a % 1'000'000));
  return buf;
}

// The registration recorded with the session, for the header (nothing when
// the session has none or it cannot be read).
void AppendRegistration(std::string& out, const std::string& registration_json) {
  const auto j = nlohmann::json::parse(registration_json, nullptr, /*allow_exceptions=*/false);
  if (!j.is_object() || !j.contains("ct_from_world")) return;
  const auto& t = j["ct_from_world"];
  Eigen::Matrix4d ct = Eigen::Matrix4d::Identity();
  try {
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) ct(r, c) = t.at("R").at(r).at(c).get<double>();
      ct(r, 3) = t.at("t").at(r).get<double>();
    }
  } catch (const nlohmann::json::exception&) {
    return;  // a malformed record: the header goes without it
  }
  out += "TrackerToCTTransform = ";
  AppendMatrix(out, ct);
  out += "\nTrackerToRASTransform = ";
  AppendMatrix(out, Eigen::Vector4d(-1, -1, 1, 1).asDiagonal() * ct);
  out += '\n';
  if (j.contains("source") && j["source"].is_string()) {
    out += "RegistrationSource = " + OneLine(j["source"].get<std::string>()) + '\n';
  }
  if (j.contains("fre_mm") && j["fre_mm"].is_number()) {
    out += "RegistrationFreMm = ";
    AppendNumber(out, j["fre_mm"].get<double>());
    out += '\n';
  }
}

// Tracker from tool, and tracker from tip (the tool's axes at the tip).
std::pair<Eigen::Matrix4d, Eigen::Matrix4d> SampleFrames(const Sample& s,
                                                         const Eigen::Vector3d& tip_in_tool) {
  const Eigen::Quaterniond q(s.rotation[0], s.rotation[1], s.rotation[2], s.rotation[3]);
  const Eigen::Matrix3d r = q.normalized().toRotationMatrix();
  const Eigen::Vector3d tip(s.tip[0], s.tip[1], s.tip[2]);
  Eigen::Matrix4d tool = Eigen::Matrix4d::Identity(), tip_frame = Eigen::Matrix4d::Identity();
  tool.topLeftCorner<3, 3>() = r;
  tool.topRightCorner<3, 1>() = tip - r * tip_in_tool;
  tip_frame.topLeftCorner<3, 3>() = r;
  tip_frame.topRightCorner<3, 1>() = tip;
  return {tool, tip_frame};
}

void AppendFrame(std::string& out, size_t index, const Sample& s, const std::string& tool,
                 const Eigen::Vector3d& tip_in_tool) {
  char prefix[32];
  std::snprintf(prefix, sizeof prefix, "Seq_Frame%04zu_", index);
  const auto [tool_m, tip_m] =
      s.visible ? SampleFrames(s, tip_in_tool)
                : std::pair{Eigen::Matrix4d::Identity().eval(), Eigen::Matrix4d::Identity().eval()};
  const char* status = s.visible ? "OK" : "INVALID";
  out += std::string(prefix) + "FrameNumber = " + std::to_string(index) + '\n';
  out += std::string(prefix) + "Timestamp = " + Seconds(s.t_us) + '\n';
  out += std::string(prefix) + "UnfilteredTimestamp = " + Seconds(s.t_us) + '\n';
  for (const auto& [name, m] :
       {std::pair{tool + "ToTracker", tool_m}, std::pair{tool + "TipToTracker", tip_m}}) {
    out += std::string(prefix) + name + "Transform = ";
    AppendMatrix(out, m);
    out += '\n' + std::string(prefix) + name + "TransformStatus = " + status + '\n';
  }
}

}  // namespace

std::string PathToSequenceMetafile(const SessionRecord& session, std::span<const Sample> samples,
                                   const SequenceExportOptions& options) {
  const std::string tool = core::PlusFrameName(options.tool_name);
  std::string out =
      "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n"
      "CompressedData = False\nTransformMatrix = 1 0 0 0 1 0 0 0 1\nOffset = 0 0 0\n"
      "CenterOfRotation = 0 0 0\nAnatomicalOrientation = RAI\nElementSpacing = 1 1 1\n"
      "DimSize = 1 1 " +
      std::to_string(samples.size()) +
      "\nKinds = domain domain list\nElementType = MET_UCHAR\n"
      "DefaultFrameTransformName = " +
      tool + "ToTrackerTransform\n";
  out += "StationSession = " + std::to_string(session.id) + '\n';
  out += "StationTrainee = " + OneLine(session.trainee) + '\n';
  out += "StationTask = " + OneLine(session.task) + '\n';
  AppendRegistration(out, session.registration_json);
  out.reserve(out.size() + samples.size() * 520);
  for (size_t i = 0; i < samples.size(); ++i) {
    AppendFrame(out, i, samples[i], tool, options.tip_in_tool);
  }
  // The pixel data: one zero byte per frame (no images, as PLUS writes
  // tracker-only sequences).
  out += "ElementDataFile = LOCAL\n";
  out.append(samples.size(), '\0');
  return out;
}

}  // namespace station::server::sessions
