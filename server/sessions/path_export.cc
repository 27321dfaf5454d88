// JSON and CSV encoders of a recorded path.
#include "server/sessions/path_export.h"

#include <charconv>
#include <nlohmann/json.hpp>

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
