// Slicer markups and ITK transform files (see slicer_files.h for frames).
#include "server/registration/slicer_files.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

namespace station::server::registration {
namespace {

using core::Fail;

// LPS <-> RAS: x and y change sign (the map is its own inverse).
Eigen::Vector3d FlipXY(const Eigen::Vector3d& p) { return {-p.x(), -p.y(), p.z()}; }
const Eigen::Matrix3d kRasFromLps = Eigen::Vector3d(-1, -1, 1).asDiagonal();

std::string Lower(std::string text) {
  for (char& c : text) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return text;
}

bool EndsWith(const std::string& text, const std::string& tail) {
  return text.size() >= tail.size() &&
         text.compare(text.size() - tail.size(), tail.size(), tail) == 0;
}

std::string Number(double v) {
  char buf[32];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);
  return std::string(buf, r.ptr);
}

std::string Trim(std::string_view text) {
  size_t a = 0, b = text.size();
  while (a < b && std::isspace(static_cast<unsigned char>(text[a]))) ++a;
  while (b > a && std::isspace(static_cast<unsigned char>(text[b - 1]))) --b;
  return std::string(text.substr(a, b - a));
}

// One CSV line; double-quoted fields may hold commas (Slicer quotes them).
std::vector<std::string> SplitCsv(const std::string& line) {
  std::vector<std::string> fields(1);
  bool quoted = false;
  for (size_t i = 0; i < line.size(); ++i) {
    const char c = line[i];
    if (quoted && c == '"' && i + 1 < line.size() && line[i + 1] == '"') {
      fields.back() += '"';
      ++i;
    } else if (c == '"') {
      quoted = !quoted;
    } else if (c == ',' && !quoted) {
      fields.emplace_back();
    } else {
      fields.back() += c;
    }
  }
  return fields;
}

// "LPS" / "RAS" (any case), and .fcsv's legacy 0 (RAS) / 1 (LPS).
core::Result<bool> IsRas(const std::string& system, const std::string& where) {
  const std::string s = Lower(Trim(system));
  if (s == "ras" || s == "0") return true;
  if (s == "lps" || s == "1") return false;
  return Fail(where + ": unknown coordinate system \"" + system + "\" (expected LPS or RAS)");
}

core::Result<MarkupPoint> JsonPoint(const nlohmann::json& cp, bool ras, const std::string& where) {
  if (!cp.is_object() || !cp.contains("position") || !cp["position"].is_array() ||
      cp["position"].size() != 3) {
    return Fail(where + ".position: expected [x, y, z]");
  }
  MarkupPoint p;
  for (size_t k = 0; k < 3; ++k) {
    const auto& v = cp["position"][k];
    if (!v.is_number() || !std::isfinite(v.get<double>())) {
      return Fail(where + ".position: expected three finite numbers");
    }
    p.lps[static_cast<int>(k)] = v.get<double>();
  }
  if (ras) p.lps = FlipXY(p.lps);
  if (cp.contains("label") && cp["label"].is_string()) p.label = cp["label"].get<std::string>();
  return p;
}

core::Result<std::vector<MarkupPoint>> MarkupPoints(const nlohmann::json& markup,
                                                    const std::string& where) {
  bool ras = false;  // the schema's default is LPS
  if (markup.contains("coordinateSystem")) {
    if (!markup["coordinateSystem"].is_string())
      return Fail(where + ".coordinateSystem: not a string");
    auto r = IsRas(markup["coordinateSystem"].get<std::string>(), where);
    if (!r.ok()) return r.error();
    ras = *r;
  }
  std::vector<MarkupPoint> out;
  if (!markup.contains("controlPoints")) return out;
  if (!markup["controlPoints"].is_array()) return Fail(where + ".controlPoints: not an array");
  for (size_t i = 0; i < markup["controlPoints"].size(); ++i) {
    auto p = JsonPoint(markup["controlPoints"][i], ras,
                       where + ".controlPoints[" + std::to_string(i) + "]");
    if (!p.ok()) return p.error();
    out.push_back(std::move(p).value());
  }
  return out;
}

// The .fcsv column of each field we read.
struct FcsvColumns {
  size_t x = 1, y = 2, z = 3, label = 11;
};

FcsvColumns ColumnsFrom(const std::string& header) {
  FcsvColumns c;
  const auto names = SplitCsv(header);
  for (size_t i = 0; i < names.size(); ++i) {
    const std::string n = Trim(names[i]);
    if (n == "x") c.x = i;
    if (n == "y") c.y = i;
    if (n == "z") c.z = i;
    if (n == "label") c.label = i;
  }
  return c;
}

core::Result<MarkupPoint> FcsvPoint(const std::string& line, const FcsvColumns& columns, bool ras,
                                    const std::string& where) {
  const auto fields = SplitCsv(line);
  if (fields.size() <= std::max({columns.x, columns.y, columns.z})) {
    return Fail(where + ": expected x, y, z columns");
  }
  MarkupPoint p;
  const size_t cols[3] = {columns.x, columns.y, columns.z};
  for (int k = 0; k < 3; ++k) {
    const std::string f = Trim(fields[cols[k]]);
    double v = 0;
    const auto r = std::from_chars(f.data(), f.data() + f.size(), v);
    if (r.ec != std::errc() || r.ptr != f.data() + f.size() || !std::isfinite(v)) {
      return Fail(where + ": \"" + f + "\" is not a finite number");
    }
    p.lps[k] = v;
  }
  if (ras) p.lps = FlipXY(p.lps);
  if (columns.label < fields.size()) p.label = fields[columns.label];
  return p;
}

std::string FcsvField(const std::string& text) {
  if (text.find_first_of(",\"") == std::string::npos) return text;
  std::string quoted = "\"";
  for (char c : text) {
    if (c == '"') quoted += '"';
    quoted += c;
  }
  return quoted + '"';
}

}  // namespace

core::Result<std::vector<MarkupPoint>> ParseMarkupsJson(std::string_view text,
                                                        const std::string& source) {
  const auto json = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (!json.is_object() || !json.contains("markups") || !json["markups"].is_array()) {
    return Fail(source + ": not a Slicer markups file (no \"markups\" array)");
  }
  std::vector<MarkupPoint> out;
  for (size_t m = 0; m < json["markups"].size(); ++m) {
    auto points = MarkupPoints(json["markups"][m], source + ": markups[" + std::to_string(m) + "]");
    if (!points.ok()) return points.error();
    out.insert(out.end(), points->begin(), points->end());
  }
  if (out.empty()) return Fail(source + ": no control points");
  return out;
}

core::Result<std::vector<MarkupPoint>> ParseFcsv(std::string_view text, const std::string& source) {
  bool ras = true;  // files before Slicer 4.11 had no system line and were RAS
  FcsvColumns columns;
  std::vector<MarkupPoint> out;
  std::istringstream in{std::string(text)};
  std::string line;
  for (int number = 1; std::getline(in, line); ++number) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    const std::string where = source + ":" + std::to_string(number);
    if (line.rfind('#', 0) == 0) {
      const std::string body = Trim(std::string_view(line).substr(1));
      const size_t eq = body.find('=');
      if (eq == std::string::npos) continue;
      const std::string key = Lower(Trim(std::string_view(body).substr(0, eq)));
      const std::string value = Trim(std::string_view(body).substr(eq + 1));
      if (key == "coordinatesystem") {
        auto r = IsRas(value, where);
        if (!r.ok()) return r.error();
        ras = *r;
      } else if (key == "columns") {
        columns = ColumnsFrom(value);
      }
      continue;
    }
    if (Trim(line).empty()) continue;
    auto p = FcsvPoint(line, columns, ras, where);
    if (!p.ok()) return p.error();
    out.push_back(std::move(p).value());
  }
  if (out.empty()) return Fail(source + ": no points");
  return out;
}

bool IsMarkupsFileName(const std::string& file_name) {
  const std::string n = Lower(file_name);
  return EndsWith(n, ".mrk.json") || EndsWith(n, ".fcsv");
}

core::Result<std::vector<MarkupPoint>> ParseMarkupsFile(std::string_view text,
                                                        const std::string& file_name) {
  const std::string n = Lower(file_name);
  if (EndsWith(n, ".mrk.json")) return ParseMarkupsJson(text, file_name);
  if (EndsWith(n, ".fcsv")) return ParseFcsv(text, file_name);
  return Fail(file_name + ": not a Slicer markups file (.mrk.json or .fcsv)");
}

std::string EncodeMarkupsJson(const std::vector<MarkupPoint>& points, const std::string& name) {
  nlohmann::json control = nlohmann::json::array();
  for (size_t i = 0; i < points.size(); ++i) {
    const auto& p = points[i];
    control.push_back({{"id", std::to_string(i + 1)},
                       {"label", p.label},
                       {"description", ""},
                       {"associatedNodeID", ""},
                       {"position", {p.lps.x(), p.lps.y(), p.lps.z()}},
                       {"selected", true},
                       {"locked", false},
                       {"visibility", true},
                       {"positionStatus", "defined"}});
  }
  const nlohmann::json markup = {
      {"type", "Fiducial"},        {"name", name},
      {"coordinateSystem", "LPS"}, {"coordinateUnits", "mm"},
      {"locked", false},           {"labelFormat", "%N-%d"},
      {"controlPoints", control},  {"measurements", nlohmann::json::array()}};
  const nlohmann::json out = {{"@schema",
                               "https://raw.githubusercontent.com/slicer/slicer/master/Modules/"
                               "Loadable/Markups/Resources/Schema/markups-schema-v1.0.3.json#"},
                              {"markups", {markup}}};
  return out.dump(2, ' ', false, nlohmann::json::error_handler_t::replace) + "\n";
}

std::string EncodeFcsv(const std::vector<MarkupPoint>& points) {
  std::string out =
      "# Markups fiducial file version = 4.11\n# CoordinateSystem = LPS\n"
      "# columns = id,x,y,z,ow,ox,oy,oz,vis,sel,lock,label,desc,associatedNodeID\n";
  for (size_t i = 0; i < points.size(); ++i) {
    const auto& p = points[i];
    out += std::to_string(i + 1) + ',' + Number(p.lps.x()) + ',' + Number(p.lps.y()) + ',' +
           Number(p.lps.z()) + ",0,0,0,1,1,1,0," + FcsvField(p.label) + ",,\n";
  }
  return out;
}

core::Result<std::vector<int>> FiducialIds(const std::vector<MarkupPoint>& points,
                                           const std::string& source) {
  std::vector<int> ids;
  std::set<int> seen;
  for (size_t i = 0; i < points.size(); ++i) {
    const std::string& label = points[i].label;
    size_t start = label.size();
    while (start > 0 && std::isdigit(static_cast<unsigned char>(label[start - 1]))) --start;
    int id = static_cast<int>(i) + 1;
    if (start < label.size() && label.size() - start < 9) id = std::stoi(label.substr(start));
    if (!seen.insert(id).second) {
      return Fail(source + ": two points have fiducial id " + std::to_string(id) +
                  " (ids come from the labels' trailing digits)");
    }
    ids.push_back(id);
  }
  return ids;
}

std::string EncodeItkTfm(const core::RigidTransform& ct_from_world) {
  const core::RigidTransform world_from_ct = ct_from_world.Inverse();
  const Eigen::Matrix3d m = kRasFromLps * world_from_ct.rotation;
  const Eigen::Vector3d t = kRasFromLps * world_from_ct.translation;
  std::string out = "#Insight Transform File V1.0\n#Transform 0\n";
  out += "Transform: AffineTransform_double_3_3\nParameters:";
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) out += ' ' + Number(m(r, c));
  for (int k = 0; k < 3; ++k) out += ' ' + Number(t[k]);
  out += "\nFixedParameters: 0 0 0\n";
  return out;
}

core::Result<core::RigidTransform> ParseItkTfm(std::string_view text, const std::string& source) {
  std::map<std::string, std::string> fields;
  std::istringstream in{std::string(text)};
  std::string line;
  while (std::getline(in, line)) {
    const size_t colon = line.find(':');
    if (line.rfind('#', 0) == 0 || colon == std::string::npos) continue;
    const std::string key = Trim(std::string_view(line).substr(0, colon));
    if (fields.count(key)) return Fail(source + ": more than one transform (expected one)");
    fields[key] = Trim(std::string_view(line).substr(colon + 1));
  }
  const std::string type = fields.count("Transform") ? fields["Transform"] : "";
  if (type != "AffineTransform_double_3_3" && type != "AffineTransform_float_3_3") {
    return Fail(source + ": expected an AffineTransform_double_3_3, not \"" + type + "\"");
  }
  std::vector<double> p, fixed;
  for (auto [name, into] : {std::pair{"Parameters", &p}, std::pair{"FixedParameters", &fixed}}) {
    std::istringstream values(fields[name]);
    for (double v; values >> v;) into->push_back(v);
  }
  if (p.size() != 12) return Fail(source + ": Parameters must hold 12 numbers");
  if (fixed.size() != 3 || Eigen::Vector3d(fixed[0], fixed[1], fixed[2]).norm() > 1e-9) {
    return Fail(source + ": FixedParameters (the centre) must be 0 0 0");
  }
  Eigen::Matrix3d m;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) m(r, c) = p[static_cast<size_t>(3 * r + c)];
  const core::RigidTransform world_from_ct{kRasFromLps * m,
                                           kRasFromLps * Eigen::Vector3d(p[9], p[10], p[11])};
  const Eigen::Matrix3d& r = world_from_ct.rotation;
  if ((r.transpose() * r - Eigen::Matrix3d::Identity()).norm() > 1e-6 || r.determinant() < 0) {
    return Fail(source + ": the matrix is not a rotation (a rigid registration is expected)");
  }
  return world_from_ct.Inverse();
}

}  // namespace station::server::registration
